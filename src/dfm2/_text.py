"""Showing text that came from outside (scenario files, labels, library entries, logs,
error messages) on a terminal: never as rich markup, never with raw control
characters. Every place that prints such text goes through one of these:

* :func:`shown` inside a rich markup string (``f"[bold]name[/bold]: {shown(name)}"``);
* :func:`literal` as a rich renderable (a ``Table`` cell or title, ``console.print``);
* :func:`printable` where no markup is read (``console.print(..., markup=False)``).
"""

from __future__ import annotations

import unicodedata

from rich.markup import escape
from rich.text import Text


def printable(text: object, keep: str = "\n\t") -> str:
    """``str(text)`` with every control character but those in ``keep`` (newline and
    tab) written as an escape (``\\x1b``, ``\\u200e``, ``\\n``…), so it cannot move the
    cursor, recolour the terminal or hide what follows."""
    out = []
    for ch in str(text):
        if ch in keep or unicodedata.category(ch) not in ("Cc", "Cf"):
            out.append(ch)
        else:
            out.append(ch.encode("unicode_escape").decode("ascii"))
    return "".join(out)


def shown(text: object) -> str:
    """Outside text for a rich markup string: :func:`printable` and markup-escaped
    (``[/bold]`` in a scenario name is printed, not interpreted)."""
    return escape(printable(text))


def literal(text: object, style: str = "") -> Text:
    """Outside text as a rich ``Text`` (no markup is read from it) with its control
    characters escaped (:func:`printable`), in ``style``."""
    return Text(printable(text), style=style)
