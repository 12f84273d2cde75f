"""What the packages' ``register(subparsers)`` functions share: a command group
(``dfm2 library list``, ``dfm2 scenario validate`` …) whose action is required."""

from __future__ import annotations

import argparse


def command_group(
    subparsers: argparse._SubParsersAction, name: str, help_text: str, description: str
) -> argparse._SubParsersAction:
    """Add ``dfm2 NAME`` (with ``help_text`` in ``dfm2 --help`` and ``description`` in
    ``dfm2 NAME --help``) and return its sub-parsers, one per action; an action must be
    given (``dfm2 NAME`` alone is a usage error), stored as ``args.NAME_command``."""
    parser = subparsers.add_parser(name, help=help_text, description=description)
    actions = parser.add_subparsers(dest=f"{name}_command", metavar="ACTION")
    actions.required = True
    return actions
