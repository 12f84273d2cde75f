"""Hypothesis strategies that spoil a valid document (a scenario's or a library
export's nested dicts and lists) the ways a hand-edited or hostile file does: wrong
types, missing and unknown keys, NaN and infinities, huge, tiny and negative
numbers, markup and control characters, deep nesting; and its text: truncated, a
line of garbage, nesting past the parsers' limit.

Each mutation is plain data (``("set", path, value)`` …) so hypothesis shrinks a
failure to the one edit that causes it and prints it.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from typing import Any

from hypothesis import strategies as st

Path = tuple[str | int, ...]

ODD_SCALARS: tuple[Any, ...] = (
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    -1e308,
    5e-324,
    -1.0,
    0,
    0.0,
    -(2**63),
    2**63 - 1,
    10**30,
    True,
    False,
    "",
    " ",
    "fan [/bold] \x1b[31mred\x00",
    "ü" * 300,
)
ODD_CONTAINERS: tuple[Any, ...] = (
    [],
    [1],
    [1.0, 2.0],
    [math.nan, 0.0, 0.0],
    [1e308, -1e308, 1e308],
    [[1.0, 2.0, 3.0]],
    ["a", "b", "c"],
    {},
    {"x": 1},
    [[[[[[[[1]]]]]]]],
)


def odd_values() -> st.SearchStrategy[Any]:
    """A value no schema field expects, or one at the edge of what it takes."""
    return st.one_of(
        st.sampled_from(ODD_SCALARS),
        st.sampled_from(ODD_CONTAINERS),
        st.integers(),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=12),
    )


def node_paths(doc: Any, prefix: Path = ()) -> Iterator[Path]:
    """The path of every node under ``doc`` (dict keys and list indices), leaves and
    containers, in document order."""
    items = (
        doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    )
    for key, value in items:
        yield (*prefix, key)
        yield from node_paths(value, (*prefix, key))


def mutations(doc: Any) -> st.SearchStrategy[tuple[Any, ...]]:
    """One edit of ``doc``: set a node to an odd value, delete it, multiply a number by
    a huge or negative factor, or add an unknown key to a table."""
    paths = list(node_paths(doc))
    tables: list[Path] = [(), *(p for p in paths if isinstance(_get(doc, p), dict))]
    return st.one_of(
        st.tuples(st.just("set"), st.sampled_from(paths), odd_values()),
        st.tuples(st.just("delete"), st.sampled_from(paths)),
        st.tuples(st.just("scale"), st.sampled_from(paths), st.sampled_from((1e300, -1.0, 1e-300))),
        st.tuples(st.just("unknown"), st.sampled_from(tables), st.text(min_size=1, max_size=8)),
    )


def _get(doc: Any, path: Path) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def apply(doc: Any, edits: list[tuple[Any, ...]]) -> Any:
    """A copy of ``doc`` with ``edits`` applied in turn (one whose path an earlier
    edit removed is skipped)."""
    out = copy.deepcopy(doc)
    for op, path, *rest in edits:
        try:
            parent = _get(out, path[:-1]) if path else out
            if op == "unknown":
                parent = _get(out, path)
                if isinstance(parent, dict):
                    parent[rest[0]] = 1.0
                continue
            key = path[-1]
            if op == "set":
                parent[key] = rest[0]
            elif op == "delete":
                del parent[key]
            elif op == "scale" and _is_number(parent[key]):
                parent[key] = parent[key] * rest[0]
            elif op == "scale" and isinstance(parent[key], list):
                parent[key] = [v * rest[0] if _is_number(v) else v for v in parent[key]]
        except (KeyError, IndexError, TypeError):
            continue
    return out


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def text_mutations() -> st.SearchStrategy[tuple[Any, ...]]:
    """One edit of a file's text: cut it at a fraction of its length, insert a line of
    garbage at a fraction of its lines, or a value nested ``depth`` levels deep."""
    fraction = st.floats(0.0, 1.0)
    return st.one_of(
        st.tuples(st.just("truncate"), fraction),
        st.tuples(st.just("line"), fraction, st.text(max_size=30)),
        st.tuples(st.just("deep"), fraction, st.sampled_from((10, 64, 65, 3000, 100_000))),
    )


def apply_text(text: str, edit: tuple[Any, ...], *, syntax: str) -> str:
    """``text`` with one :func:`text_mutations` edit; ``syntax`` (``"toml"`` or
    ``"json"``) decides how a deep value is written."""
    op, where, *rest = edit
    if op == "truncate":
        return text[: int(where * len(text))]
    lines = text.splitlines(keepends=True)
    at = int(where * len(lines))
    if op == "line":
        line = rest[0]
    else:
        depth = rest[0]
        value = "[" * depth + "]" * depth
        line = f"deep = {value}" if syntax == "toml" else f'"deep": {value}, '
        if syntax == "json":  # inside the top-level object, after its opening brace
            return text.replace("{", "{" + line, 1)
    return "".join([*lines[:at], line + "\n", *lines[at:]])
