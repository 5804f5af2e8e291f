"""The ``--set KEY=VALUE`` option shared by the training commands."""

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
