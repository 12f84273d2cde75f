"""The ``dfm2`` command line.

Each command group lives beside the package it drives and registers itself here
through a ``register(subparsers)`` function, so this module stays a table of
contents rather than a pile of code.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from rich.console import Console

from dfm2._text import printable

# (module, attribute) pairs: each attribute is ``register(subparsers) -> None``.
_COMMAND_GROUPS: tuple[tuple[str, str], ...] = (
    ("dfm2.eval.warehouse.demo", "register"),
    ("dfm2.eval.characterise.cli", "register"),
    ("dfm2.library.cli", "register"),
    ("dfm2.sim.cli", "register"),
    ("dfm2.eval.attribution.cli", "register"),
    ("dfm2.eval.bench_cli", "register"),
    ("dfm2.eval.sweep_cli", "register"),
    ("dfm2.eval.rosbag.cli", "register"),
)


class CliError(Exception):
    """An error the CLI reports as one clear line (exit code 2) instead of a traceback."""


def build_parser() -> argparse.ArgumentParser:
    """The full ``dfm2`` argument parser with every registered command group."""
    import importlib

    parser = argparse.ArgumentParser(
        prog="dfm2",
        description="Don't Fool Me Twice: learn from the things that hurt your robot.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module_name, attr in _COMMAND_GROUPS:
        register: Callable[[argparse._SubParsersAction], None] = getattr(
            importlib.import_module(module_name), attr
        )
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dfm2`` console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    err = Console(stderr=True)
    try:
        return int(args.func(args) or 0)
    except (CliError, ValueError, OSError) as exc:  # OSError: a path that cannot be used
        err.print(f"[bold red]dfm2 {args.command}: error:[/] ", end="")
        err.print(printable(exc), markup=False, highlight=False)
        return 2


if __name__ == "__main__":
    sys.exit(main())
