"""Options shared by the commands: ``--set KEY=VALUE`` (training) and ``--threads``."""

from __future__ import annotations


def add_set_argument(p, examples: str) -> None:
    """Add the repeatable ``--set KEY=VALUE`` config override (collected in ``overrides``)."""
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"override any config value, e.g. {examples} (repeatable)",
    )


def apply_threads(threads: int | None) -> None:
    """Set the CPU thread count of torch, onnxruntime and numpy's BLAS
    (:func:`cass.threads.set_threads`; ``None``: leave the defaults), refusing a
    non-positive one."""
    if threads is None:
        return
    from cass.errors import InputError
    from cass.threads import set_threads

    if threads < 1:
        raise InputError(f"--threads {threads}: expected a positive number")
    set_threads(threads)
