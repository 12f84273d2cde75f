"""The nesting limit of outside JSON and TOML (`dfm2._parse`): measured on the text
outside strings and comments, exact on well-formed files, refused before parsing."""

from __future__ import annotations

import json
import tomllib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dfm2._parse import MAX_NESTING_DEPTH, loads_json, loads_toml, nesting_depth


def test_brackets_in_strings_and_comments_do_not_count() -> None:
    toml = (
        "a = [[1], {b = \"[[[[\" }, '[[']  # [[[[[\n"
        "[[tables]]\n"
        'x = """ [[[ \\""" ]"""""\n'
        "y = '''[[[['''\n"
        "z = [1]\n"
    )
    assert (
        tomllib.loads(toml)["tables"][0]["x"] == ' [[[ """ ]""'
    )  # what the scanner must step over
    assert nesting_depth(toml, "toml") == (2, 5)  # the second [ of a = [[
    assert nesting_depth('{"k": "[[[\\"[[", "l": [[]]}', "json") == (3, 23)


def test_the_limit_is_exact_and_named() -> None:
    ok = "[" * MAX_NESTING_DEPTH + "]" * MAX_NESTING_DEPTH
    assert nesting_depth(ok, "json")[0] == MAX_NESTING_DEPTH
    assert loads_json(ok) == json.loads(ok)
    deep = "[" + ok + "]"
    with pytest.raises(json.JSONDecodeError, match="MAX_NESTING_DEPTH = 64") as info:
        loads_json(deep)
    assert info.value.pos == MAX_NESTING_DEPTH  # the first bracket too deep
    assert loads_toml(f"v = {ok}")["v"] == json.loads(ok)
    with pytest.raises(tomllib.TOMLDecodeError, match=r"MAX_NESTING_DEPTH .* column 69"):
        loads_toml(f"v = {deep}")
    dotted = ".".join(["k"] * (MAX_NESTING_DEPTH + 1)) + " = 1"  # tables with no bracket
    assert loads_toml(dotted)["k"]["k"]["k"]  # 64 tables below the document: the limit
    dotted = "k." + dotted
    with pytest.raises(tomllib.TOMLDecodeError, match="dotted keys"):
        loads_toml(dotted)
    with pytest.raises(ValueError, match="syntax: 'json' or 'toml'"):
        nesting_depth("[]", "yaml")


def test_a_huge_nesting_is_refused_fast() -> None:
    import time

    t0 = time.perf_counter()
    with pytest.raises(json.JSONDecodeError):
        loads_json("[" * 5_000_000)
    assert time.perf_counter() - t0 < 1.0  # stops at the first level past the limit


_scalars = st.one_of(st.integers(-5, 5), st.text(alphabet="[]{}\"\\' #x\n", max_size=6))
_json_data = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=3), inner, max_size=3)
    ),
    max_leaves=12,
)


def _depth(value: object) -> int:
    if isinstance(value, dict):
        return 1 + max(map(_depth, value.values()), default=0)
    if isinstance(value, list):
        return 1 + max(map(_depth, value), default=0)
    return 0


@settings(max_examples=150, deadline=None, derandomize=True)
@given(_json_data)
def test_the_measured_depth_is_the_true_depth_of_any_json(value) -> None:
    text = json.dumps(value)
    assert nesting_depth(text, "json")[0] == _depth(value)
    assert loads_json(text) == value
