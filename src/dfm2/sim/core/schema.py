"""Scenario-file machinery every embodiment's schema shares: dataclasses ⇄ plain data
⇄ TOML, with types from the dataclasses' hints and range rules per (class, field).

Every problem is a :class:`ScenarioError` (a ``ValueError``) whose message starts with
the key path, e.g. ``hazards[2].strength_mps: must be in (0, 30], got -1`` (0-based
indices), preceded by the file name for files. A schema module registers its rules
with :func:`register_rules`; a field added to a spec dataclass is read, written and
type-checked with no change here.

Writing uses a small emitter rather than ``tomli_w``: that writes every vector one
number per line and nested specs as inline tables, which makes files people are meant
to read and edit hard to read; the emitter writes vectors inline and arrays of tables
as ``[[name]]`` headers.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any, Generic, TypeVar

from dfm2 import _files as files
from dfm2._parse import loads_toml as parse_toml
from dfm2.sim.core.specs import CAMERA_BACKENDS, CameraSpec

T = TypeVar("T")
_Points = list[tuple[str, Any]]  # (key path, point) pairs to check against the world bounds


class ScenarioError(ValueError):
    """A scenario that cannot be used; ``key_path`` names the offending key."""

    def __init__(self, key_path: str, problem: str, source: str | None = None) -> None:
        self.key_path, self.problem, self.source = key_path, problem, source
        text = f"{key_path}: {problem}" if key_path else problem
        super().__init__(f"{source}: {text}" if source else text)

    def __reduce__(self) -> tuple[type, tuple[str, str, str | None]]:
        # pickled by its own arguments, so it crosses a process pool intact
        return type(self), (self.key_path, self.problem, self.source)


# ---------------------------------------------------------------- schema from type hints
@dataclasses.dataclass(frozen=True)
class _Field:
    name: str
    kind: str  # float | int | str | bool | vec (fixed-length numbers) | table | tables
    length: int  # vec: number of components
    cls: Any  # table / tables: the dataclass
    optional: bool  # None allowed (omitted from files)
    required: bool  # no default


@cache
def _fields(cls: type) -> tuple[_Field, ...]:
    out, hints = [], typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint, optional = hints[f.name], False
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            optional, (hint,) = True, [a for a in typing.get_args(hint) if a is not type(None)]
        args, kind = typing.get_args(hint), (hint.__name__ if isinstance(hint, type) else "")
        if dataclasses.is_dataclass(hint):
            kind, length, sub = "table", 0, hint
        elif len(args) == 2 and args[1] is Ellipsis and dataclasses.is_dataclass(args[0]):
            kind, length, sub = "tables", 0, args[0]
        elif typing.get_origin(hint) is tuple and args and all(a is float for a in args):
            kind, length, sub = "vec", len(args), None
        elif kind in ("float", "int", "str", "bool"):
            length, sub = 0, None
        else:
            raise TypeError(f"schema: unsupported type {hint!r} of {cls.__name__}.{f.name}")
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        out.append(_Field(f.name, kind, length, sub, optional, required))
    return tuple(out)


# Every number in a scenario is an SI quantity (m, s, m/s, rad …) no larger than this in
# magnitude: 1000 km, 11 days. Far beyond any world, it keeps squares and products of
# coordinates (distances, box corners) well inside float range.
MAX_MAGNITUDE = 1e6
_TOO_LARGE = f"must be within ±{MAX_MAGNITUDE:g} (the limit, MAX_MAGNITUDE)"


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


_SCALARS = {
    "float": (int | float, "a number"),
    "int": (int, "an integer"),
    "str": (str, "a string"),
    "bool": (bool, "a boolean"),
}


def _describe(v: object) -> str:
    if isinstance(v, Mapping):
        return "a table"
    if isinstance(v, list | tuple):
        return f"{type(v).__name__} of {len(v)} item(s)"
    text = repr(v)
    return f"{type(v).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def _coerce_table(cls: type, value: Any, path: str, points: _Points | None) -> Any:
    """Build ``cls`` from a mapping (``points`` None) or check an instance of it, applying
    ``_RULES`` and collecting its world points into ``points``."""
    fields, strict = _fields(cls), points is not None
    if strict and not isinstance(value, cls):
        raise ScenarioError(
            path or "scenario", f"expected {cls.__name__}, got {type(value).__name__}"
        )
    if not strict and not isinstance(value, Mapping):
        raise ScenarioError(path or "scenario", f"expected a table, got {_describe(value)}")
    items = {f.name: getattr(value, f.name) for f in fields} if strict else value
    allowed = [f.name for f in fields]
    for key in items:
        if key not in allowed:
            prefix = f"{path}." if path else ""
            raise ScenarioError(f"{prefix}{key}", f"unknown key (allowed: {', '.join(allowed)})")
    kwargs = {}
    for f in fields:
        key_path, v = f"{path}.{f.name}" if path else f.name, items.get(f.name)
        if v is None:
            if f.required or (strict and not f.optional):
                problem = "must not be None" if strict else "missing required key"
                raise ScenarioError(key_path, problem)
            continue
        kwargs[f.name] = _coerce(f, v, key_path, points)
        if strict and (cls, f.name) in _RULES:
            _apply_rule(_RULES[cls, f.name], kwargs[f.name], key_path, points)
    return value if strict else cls(**kwargs)


def _coerce(f: _Field, v: Any, path: str, points: _Points | None) -> Any:
    seq = tuple if points is not None else (list, tuple)
    if f.kind in _SCALARS:
        cls, expected = _SCALARS[f.kind]
        if not isinstance(v, cls) or (isinstance(v, bool) and f.kind != "bool"):
            raise ScenarioError(path, f"expected {expected}, got {_describe(v)}")
        if f.kind == "float" and not math.isfinite(v := float(v)):
            raise ScenarioError(path, f"must be finite, got {v}")
        if f.kind == "float" and abs(v) > MAX_MAGNITUDE:
            raise ScenarioError(path, f"{_TOO_LARGE}, got {v:g}")
        return v
    if f.kind == "vec":
        if not isinstance(v, seq) or len(v) != f.length or not all(map(_is_number, v)):
            what = "a tuple" if points is not None else "an array"
            raise ScenarioError(path, f"expected {what} of {f.length} numbers, got {_describe(v)}")
        if not all(map(math.isfinite, out := tuple(float(x) for x in v))):
            raise ScenarioError(path, f"must be finite, got {fmt_vec(out)}")
        if any(abs(x) > MAX_MAGNITUDE for x in out):
            raise ScenarioError(path, f"{_TOO_LARGE}, got {fmt_vec(out)}")
        return out
    if f.kind == "table":
        return _coerce_table(f.cls, v, path, points)
    if not isinstance(v, seq):
        hint = " (use double-bracket headers)" if isinstance(v, Mapping) else ""
        raise ScenarioError(path, f"expected an array of tables{hint}, got {_describe(v)}")
    return tuple(_coerce_table(f.cls, x, f"{path}[{i}]", points) for i, x in enumerate(v))


# ------------------------------------------------------------------------- value checks
@dataclasses.dataclass(frozen=True)
class OneOf:
    """Rule: the value is one of ``choices``."""

    choices: tuple[str, ...]


# (class, field) → rule: (lo, hi, lo_open, hi_open) for numbers (hi None: no upper bound),
# POSITIVE (every component > 0), WORLD (a point for the schema's bounds check), LABEL
# (non-empty) or a OneOf.
GT0, POSITIVE, WORLD, LABEL = (0.0, None, True, False), "positive", "world", "label"
UNIT = (0.0, 1.0, False, False)
_RULES: dict[tuple[type, str], Any] = {}


def fmt_num(v: float, digits: int = 6) -> str:
    """A number for a message: integers without a point, others to ``digits``."""
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else f"{v:.{digits}g}"


def fmt_vec(v: Sequence[float]) -> str:
    """A vector for a message: ``(1, 2.5, 3)``."""
    return "(" + ", ".join(fmt_num(x) for x in v) + ")"


def _apply_rule(rule: Any, v: Any, path: str, points: _Points) -> None:
    if rule == WORLD:
        points.append((path, v))
    elif rule == POSITIVE and not all(x > 0 for x in v):
        raise ScenarioError(path, f"every component must be > 0, got {fmt_vec(v)}")
    elif rule == LABEL and not v.strip():
        raise ScenarioError(path, "must not be empty")
    elif isinstance(rule, OneOf) and v not in rule.choices:
        raise ScenarioError(path, f"must be one of {', '.join(rule.choices)}, got {v!r}")
    elif isinstance(rule, tuple):
        lo, hi, lo_open, hi_open = rule
        if (v > lo if lo_open else v >= lo) and (hi is None or (v < hi if hi_open else v <= hi)):
            return
        text = f"{'>' if lo_open else '>='} {fmt_num(lo)}"
        if hi is not None:
            text = (
                f"in {'(' if lo_open else '['}{fmt_num(lo)}, {fmt_num(hi)}{')' if hi_open else ']'}"
            )
        raise ScenarioError(path, f"must be {text}, got {fmt_num(v)}")


def register_rules(rules: Mapping[tuple[type, str], Any]) -> None:
    """Add range rules (forms above) for the dataclasses of a scenario schema."""
    _RULES.update(rules)


register_rules(  # the camera both embodiments' scenarios carry
    {
        (CameraSpec, "width_px"): (16, 4096, False, False),
        (CameraSpec, "height_px"): (16, 4096, False, False),
        (CameraSpec, "fov_deg"): (10.0, 170.0, True, True),
        (CameraSpec, "rate_hz"): (0.0, 60.0, True, False),
        (CameraSpec, "max_range_m"): GT0,
        (CameraSpec, "pitch_down_deg"): (-90.0, 90.0, False, False),
        (CameraSpec, "backend"): OneOf(CAMERA_BACKENDS),
    }
)


def table_from_dict(cls: type, data: Any) -> Any:
    """Build dataclass ``cls`` from nested plain data (types checked, no range rules);
    problems are :class:`ScenarioError` s naming the key path."""
    return _coerce_table(cls, data, "", None)


def check_table(obj: Any, cls: type) -> list[tuple[str, Any]]:
    """Check that ``obj`` is a ``cls`` and its types and range rules; returns the (key
    path, point) pairs its WORLD rules collected, for the caller's bounds check."""
    points: _Points = []
    _coerce_table(cls, obj, "", points)
    return points


def table_to_dict(obj: Any) -> dict[str, Any]:
    """Nested plain data (dicts, lists, floats, ints, strings); ``None`` fields omitted."""
    out: dict[str, Any] = {}
    for f in _fields(type(obj)):
        if (v := getattr(obj, f.name)) is None:
            continue
        if f.kind == "table":
            v = table_to_dict(v)
        elif f.kind in ("tables", "vec"):
            v = [table_to_dict(x) if f.kind == "tables" else float(x) for x in v]
        out[f.name] = float(v) if f.kind == "float" else v
    return out


_BARE_KEY, _ESCAPE = re.compile(r"[A-Za-z0-9_-]+"), re.compile(r'["\\\x00-\x1f\x7f]')


def _toml_str(s: str) -> str:
    def esc(m: re.Match[str]) -> str:
        return "\\" + m.group() if m.group() in '"\\' else f"\\u{ord(m.group()):04x}"

    return '"' + _ESCAPE.sub(esc, s) + '"'


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"toml_dumps: cannot write {type(v).__name__} {v!r}")


def _emit(lines: list[str], table: Mapping[str, Any], path: tuple[str, ...]) -> None:
    nested = []
    for key, v in table.items():
        k = key if _BARE_KEY.fullmatch(key) else _toml_str(key)
        is_tables = isinstance(v, list | tuple) and v and all(isinstance(x, Mapping) for x in v)
        if isinstance(v, Mapping) or is_tables:
            nested.append(((*path, k), v))
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    for sub, v in nested:
        header = ".".join(sub)
        for item in [v] if isinstance(v, Mapping) else v:
            lines += ["", f"[{header}]" if isinstance(v, Mapping) else f"[[{header}]]"]
            _emit(lines, item, sub)


def toml_dumps(data: Mapping[str, Any], header: str | None = None) -> str:
    """TOML text for nested plain data: each table's scalars and arrays first, then its
    sub-tables and arrays of tables; ``header`` becomes leading comment lines."""
    lines = [f"# {line}" for line in (header or "").splitlines()]
    _emit(lines, data, ())
    return "\n".join(lines).strip("\n") + "\n"


def loads_toml(text: str, from_dict: Callable[[Any], T], source: str = "<string>") -> T:
    """Parse TOML text and build it with ``from_dict``; every error is a
    :class:`ScenarioError` prefixed by ``source``."""
    if not isinstance(text, str):
        raise ScenarioError("text", f"expected a str, got {type(text).__name__}", source)
    try:
        return from_dict(parse_toml(text))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("", f"invalid TOML: {exc}", source) from None
    except ScenarioError as exc:
        raise ScenarioError(exc.key_path, exc.problem, source) from None


def read_text(path: str | os.PathLike[str]) -> str:
    """A scenario file's text; unreadable or non-UTF-8 files are errors naming the file."""
    p = Path(path)
    try:
        return p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ScenarioError("", "is not UTF-8 text", str(p)) from None
    except OSError as exc:
        raise ScenarioError("", f"cannot read ({exc.strerror or exc})", str(p)) from None


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file and a rename (no half-written
    file on failure, no device or pipe replaced: :func:`dfm2._files.write_text_atomic`);
    errors are :class:`ScenarioError` s naming the file."""
    try:
        return files.write_text_atomic(path, text)
    except OSError as exc:
        raise ScenarioError("", f"cannot write ({exc.strerror or exc})", str(path)) from None


@dataclasses.dataclass(frozen=True)
class ScenarioFormat(Generic[T]):
    """One embodiment's scenario file format: its top-level dataclass, the whole-scenario
    check run after every build and before every write, and the comment header written
    at the top of files. Each method raises :class:`ScenarioError` naming the key path
    (and the file for ``load`` / ``save``)."""

    cls: type[T]
    validate: Callable[[T], None]
    header: str

    def from_dict(self, data: Mapping[str, Any]) -> T:
        """Build and validate a scenario from nested plain data (parsed TOML/JSON)."""
        scenario = table_from_dict(self.cls, data)
        self.validate(scenario)
        return scenario

    def to_dict(self, scenario: T) -> dict[str, Any]:
        """Nested plain data (dicts, lists, floats, ints, strings); ``None`` fields
        omitted."""
        return table_to_dict(scenario)

    def dumps(self, scenario: T) -> str:
        """Validate and return TOML text (``loads`` inverts it)."""
        self.validate(scenario)
        return toml_dumps(self.to_dict(scenario), header=self.header)

    def loads(self, text: str, source: str = "<string>") -> T:
        """Parse and validate TOML text; every error is prefixed by ``source``."""
        return loads_toml(text, self.from_dict, source)

    def load(self, path: str | os.PathLike[str]) -> T:
        """Read, parse and validate a scenario file; errors name the file."""
        return loads_toml(read_text(path), self.from_dict, source=str(Path(path)))

    def save(self, scenario: T, path: str | os.PathLike[str]) -> Path:
        """Validate and write ``scenario`` to ``path`` (via a temporary file and a rename)."""
        return write_text_atomic(path, self.dumps(scenario))
