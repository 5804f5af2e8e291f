"""The ``cass`` command: a thin layer that parses arguments and calls the library.

Each subcommand lives in ``cass.commands.<name>`` and provides ``add_parser(subparsers)``,
which registers its arguments and sets ``func`` to a function taking the parsed namespace.
Heavy imports happen inside those functions, so ``cass --help`` stays instant.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from cass import __version__
from cass.errors import InputError, WorkerError

COMMANDS = (
    "demo",
    "predict",
    "infer",
    "track",
    "generate",
    "shapes",
    "show",
    "evaluate",
    "export",
    "train",
    "train_segmenter",
    "train_ends",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cass", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"cass {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(f"cass.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        result = args.func(args)
    except (InputError, WorkerError, FileNotFoundError, PermissionError, IsADirectoryError) as exc:
        print(f"cass {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"cass {args.command}: interrupted; rerun the same command to resume", file=sys.stderr
        )
        return 130
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
