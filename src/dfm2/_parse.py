"""Parsing JSON and TOML that came from outside (scenario files, run configs, topic
maps, library exports, bag messages) with a named nesting limit.

Python's parsers recurse once per level of nesting, so ``[[[[…]]]]`` a few thousand
levels deep ends in a ``RecursionError`` from deep inside them (or, where the limit
is raised, a crashed interpreter). :func:`loads_json` and :func:`loads_toml` measure
the nesting on the text first, outside strings and comments, and refuse anything
deeper than :data:`MAX_NESTING_DEPTH` with the parser's own error type
(``json.JSONDecodeError`` / ``tomllib.TOMLDecodeError``, both ``ValueError`` s) and
where it happened, before the parser starts. So callers catch what they already
catch for malformed text.
"""

from __future__ import annotations

import json
import re
import tomllib
from typing import Any

MAX_NESTING_DEPTH = 64
"""Arrays, tables and objects nested deeper than this are refused. dfm2's own files
nest at most 6 levels (a run config's agent settings); 64 leaves room for anything a
person writes by hand and stays far below Python's recursion limit (1000)."""

# Tokens that can hold brackets without nesting: strings (and TOML comments). A
# multi-line TOML string may end in up to two extra quotes that belong to it.
_JSON_SKIP = r'"(?:[^"\\]|\\.)*"?'
_TOML_SKIP = (
    r'"""(?:[^\\]|\\.)*?"""(?:"{1,2})?'
    r"|'''.*?'''(?:'{1,2})?"
    r'|"(?:[^"\\\n]|\\.)*"?'
    r"|'[^'\n]*'?"
    r"|#[^\n]*"
)
_JSON_TOKENS = re.compile(rf"{_JSON_SKIP}|[\[\]{{}}]", re.S)
_TOML_TOKENS = re.compile(rf"{_TOML_SKIP}|[\[\]{{}}]", re.S)
_TOO_DEEP = f"nested too deeply (more than MAX_NESTING_DEPTH = {MAX_NESTING_DEPTH} levels)"


def nesting_depth(text: str, syntax: str, limit: int = MAX_NESTING_DEPTH) -> tuple[int, int]:
    """(depth, offset): the deepest nesting of ``[``/``{`` in JSON or TOML ``text``
    (``syntax`` ``"json"`` or ``"toml"``) outside strings and comments, and the
    character offset where it was reached. Stops at the first level past ``limit``.
    Exact for well-formed text; on malformed text it never reports more levels than
    the brackets outside strings, so the parser still gets to name the real error.
    (A TOML table header ``[[a]]`` counts as its two brackets.)"""
    if syntax not in ("json", "toml"):
        raise ValueError(f"syntax: 'json' or 'toml', got {syntax!r}")
    tokens = _JSON_TOKENS if syntax == "json" else _TOML_TOKENS
    depth = deepest = where = 0
    for m in tokens.finditer(text):
        ch = m.group()
        if ch in "[{":
            depth += 1
            if depth > deepest:
                deepest, where = depth, m.start()
                if deepest > limit:
                    break
        elif ch in "]}":
            depth = max(depth - 1, 0)
    return deepest, where


def _line_col(text: str, offset: int) -> tuple[int, int]:
    line = text.count("\n", 0, offset) + 1
    return line, offset - (text.rfind("\n", 0, offset) + 1) + 1


def loads_json(text: str) -> Any:
    """``json.loads(text)``, refusing nesting deeper than :data:`MAX_NESTING_DEPTH`
    with a ``json.JSONDecodeError`` at the first level too deep."""
    depth, where = nesting_depth(text, "json")
    if depth > MAX_NESTING_DEPTH:
        raise json.JSONDecodeError(_TOO_DEEP, text, where)
    return json.loads(text)


def loads_toml(text: str) -> dict[str, Any]:
    """``tomllib.loads(text)``, refusing nesting deeper than :data:`MAX_NESTING_DEPTH`
    (brackets before parsing, dotted keys and table headers after) with a
    ``tomllib.TOMLDecodeError`` saying where."""
    depth, where = nesting_depth(text, "toml")
    if depth > MAX_NESTING_DEPTH:
        line, col = _line_col(text, where)
        raise tomllib.TOMLDecodeError(f"{_TOO_DEEP} (at line {line}, column {col})")
    data = tomllib.loads(text)
    if _data_depth(data) > MAX_NESTING_DEPTH:  # a.b.c… = 1 nests without brackets
        raise tomllib.TOMLDecodeError(f"{_TOO_DEEP} (dotted keys or table headers)")
    return data


def _data_depth(data: Any) -> int:
    """Levels of dicts and lists below the document (a dict) in parsed data, without
    recursion."""
    deepest, stack = 0, [(data, 0)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, dict | list):
            deepest = max(deepest, depth)
            if depth <= MAX_NESTING_DEPTH:
                stack.extend(
                    (v, depth + 1) for v in (value.values() if isinstance(value, dict) else value)
                )
    return deepest
