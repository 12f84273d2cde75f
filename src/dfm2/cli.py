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
from rich.text import Text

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


def error_line(exc: BaseException) -> str:
    """The one line a refused command prints for ``exc``: an OS error as ``path:
    reason`` (``runs/x: Permission denied``; ``path -> other: reason`` for a
    rename), anything else as its message; control characters and newlines escaped."""
    if isinstance(exc, OSError) and exc.strerror:
        where = [str(f) for f in (exc.filename, exc.filename2) if f is not None]
        text = f"{' -> '.join(where)}: {exc.strerror}" if where else exc.strerror
    else:
        text = str(exc) or type(exc).__name__
    return printable(text, keep="")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dfm2`` console script; returns the process exit code.

    The one error path of every command: a ``ValueError`` (the project's own errors
    derive from it: ``ScenarioError``, ``BagError``, ``LibraryCorruptError`` …), an
    ``OSError`` (a path that cannot be read or written) or a :class:`CliError` is
    printed as one line, ``dfm2 COMMAND: error: …`` on stderr, with exit code 2 (as
    for a malformed option). Anything else is a bug and keeps its traceback.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CliError, ValueError, OSError) as exc:
        err = Console(stderr=True, soft_wrap=True, highlight=False)
        err.print(Text.assemble((f"dfm2 {args.command}: error: ", "bold red"), error_line(exc)))
        return 2


if __name__ == "__main__":
    sys.exit(main())
