"""Showing text that came from outside (scenario files, labels, library entries, logs)
on a terminal: never as rich markup, never with raw control characters."""

from __future__ import annotations

import unicodedata

from rich.markup import escape


def printable(text: object) -> str:
    """``str(text)`` with every control character but newline and tab written as an
    escape (``\\x1b``, ``\\u200e``…), so it cannot move the cursor, recolour the
    terminal or hide what follows."""
    out = []
    for ch in str(text):
        if ch in "\n\t" or unicodedata.category(ch) not in ("Cc", "Cf"):
            out.append(ch)
        else:
            out.append(ch.encode("unicode_escape").decode("ascii"))
    return "".join(out)


def shown(text: object) -> str:
    """Outside text for a rich markup string: :func:`printable` and markup-escaped
    (``[/bold]`` in a scenario name is printed, not interpreted)."""
    return escape(printable(text))
