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
    """Set torch's CPU thread count (``None``: leave torch's default), refusing a
    non-positive one."""
    if threads is None:
        return
    import torch

    from cass.errors import InputError

    if threads < 1:
        raise InputError(f"--threads {threads}: expected a positive number")
    torch.set_num_threads(threads)
