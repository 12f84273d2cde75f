"""Read, write and validate scenario files (TOML); the schema is in ``docs/scenarios.md``.

Reading uses the standard library's ``tomllib``; writing uses a small emitter for this
schema, so dump → load gives an equal :class:`Scenario`. (``tomli_w`` was tried: it
writes every vector one number per line and racks, hazards and clutter as inline
tables, which makes files people are meant to read and edit hard to read; the emitter
writes vectors inline and ``[[hazards]]`` tables.) Every problem is a
:class:`ScenarioError` (a ``ValueError``) whose message starts with the key path, e.g.
``hazards[2].strength_mps: must be in (0, 30], got -1`` (0-based indices), preceded by
the file name for files. Conversion follows the dataclasses' type hints, so a field
added to :mod:`dfm2.sim.drone.scenario` is read, written and type-checked with no change
here; its range rule is one entry of ``_RULES``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.drone.bodies import hazard_body
from dfm2.sim.drone.scenario import (
    HAZARD_KINDS,
    AisleSpec,
    CameraSpec,
    ClutterSpec,
    HazardSpec,
    RackSpec,
    RobotSpec,
    Scenario,
    WorldSpec,
)

_HEADER = "dfm2 scenario: schema, units and ranges in docs/scenarios.md"
_Points = list[tuple[str, Any]]  # (key path, point) pairs to check against the world bounds


class ScenarioError(ValueError):
    """A scenario that cannot be used; ``key_path`` names the offending key."""

    def __init__(self, key_path: str, problem: str, source: str | None = None) -> None:
        self.key_path, self.problem, self.source = key_path, problem, source
        text = f"{key_path}: {problem}" if key_path else problem
        super().__init__(f"{source}: {text}" if source else text)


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
            raise TypeError(f"scenario_io: unsupported type {hint!r} of {cls.__name__}.{f.name}")
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        out.append(_Field(f.name, kind, length, sub, optional, required))
    return tuple(out)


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
        return v
    if f.kind == "vec":
        if not isinstance(v, seq) or len(v) != f.length or not all(map(_is_number, v)):
            what = "a tuple" if points is not None else "an array"
            raise ScenarioError(path, f"expected {what} of {f.length} numbers, got {_describe(v)}")
        if not all(map(math.isfinite, out := tuple(float(x) for x in v))):
            raise ScenarioError(path, f"must be finite, got {_vec(out)}")
        return out
    if f.kind == "table":
        return _coerce_table(f.cls, v, path, points)
    if not isinstance(v, seq):
        hint = " (use double-bracket headers)" if isinstance(v, Mapping) else ""
        raise ScenarioError(path, f"expected an array of tables{hint}, got {_describe(v)}")
    return tuple(_coerce_table(f.cls, x, f"{path}[{i}]", points) for i, x in enumerate(v))


# ------------------------------------------------------------------------- value checks
# (class, field) → rule: (lo, hi, lo_open, hi_open) for numbers (hi None: no upper bound),
# "positive" (every component > 0), "world" (a point inside the world), "label"
# (non-empty), "kind" (one of HAZARD_KINDS).
_GT0, _POS, _WORLD, _LABEL = (0.0, None, True, False), "positive", "world", "label"
_RULES: dict[tuple[type, str], Any] = {
    (Scenario, "name"): _LABEL,
    (Scenario, "time_limit_s"): _GT0,
    (Scenario, "seed"): (0, None, False, False),
    (Scenario, "stall_limit_s"): _GT0,
    (WorldSpec, "size_m"): _POS,
    (RackSpec, "center_m"): _WORLD,
    (RackSpec, "size_m"): _POS,
    (RackSpec, "label"): _LABEL,
    (AisleSpec, "name"): _LABEL,
    (AisleSpec, "start_m"): _WORLD,
    (AisleSpec, "end_m"): _WORLD,
    (AisleSpec, "width_m"): _GT0,
    (RobotSpec, "start_m"): _WORLD,
    (RobotSpec, "goal_m"): _WORLD,
    (RobotSpec, "max_speed_mps"): (0.0, 10.0, True, False),
    (RobotSpec, "radius_m"): (0.0, 2.0, True, False),
    (RobotSpec, "goal_tolerance_m"): _GT0,
    (CameraSpec, "width_px"): (16, 4096, False, False),
    (CameraSpec, "height_px"): (16, 4096, False, False),
    (CameraSpec, "fov_deg"): (10.0, 170.0, True, True),
    (CameraSpec, "rate_hz"): (0.0, 60.0, True, False),
    (CameraSpec, "max_range_m"): _GT0,
    (CameraSpec, "pitch_down_deg"): (-90.0, 90.0, False, False),
    (HazardSpec, "kind"): "kind",
    (HazardSpec, "label"): _LABEL,
    (HazardSpec, "position_m"): _WORLD,
    (HazardSpec, "strength_mps"): (0.0, 30.0, True, False),
    (HazardSpec, "size_m"): _GT0,
    (HazardSpec, "gust_fraction"): (0.0, 1.0, False, True),
    (HazardSpec, "gust_period_s"): _GT0,
    (HazardSpec, "body_size_m"): _POS,
    (ClutterSpec, "label"): _LABEL,
    (ClutterSpec, "center_m"): _WORLD,
    (ClutterSpec, "size_m"): _POS,
}


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else f"{v:.6g}"


def _vec(v: Sequence[float]) -> str:
    return "(" + ", ".join(_num(x) for x in v) + ")"


def _apply_rule(rule: Any, v: Any, path: str, points: _Points) -> None:
    if rule == _WORLD:
        points.append((path, v))
    elif rule == _POS and not all(x > 0 for x in v):
        raise ScenarioError(path, f"every component must be > 0, got {_vec(v)}")
    elif rule == _LABEL and not v.strip():
        raise ScenarioError(path, "must not be empty")
    elif rule == "kind" and v not in HAZARD_KINDS:
        raise ScenarioError(path, f"must be one of {', '.join(HAZARD_KINDS)}, got {v!r}")
    elif isinstance(rule, tuple):
        lo, hi, lo_open, hi_open = rule
        if (v > lo if lo_open else v >= lo) and (hi is None or (v < hi if hi_open else v <= hi)):
            return
        text = f"{'>' if lo_open else '>='} {_num(lo)}"
        if hi is not None:
            text = f"in {'(' if lo_open else '['}{_num(lo)}, {_num(hi)}{')' if hi_open else ']'}"
        raise ScenarioError(path, f"must be {text}, got {_num(v)}")


def _check_world(s: Scenario, points: _Points) -> None:
    size = s.world.size_m
    for path, p in points:
        if not all(0.0 <= x <= lim for x, lim in zip(p, size, strict=False)):
            box = " × ".join(f"[0, {_num(lim)}]" for lim in size[: len(p)])
            raise ScenarioError(path, f"must lie inside the world {box} m, got {_vec(p)}")
    names: set[str] = set()
    for i, a in enumerate(s.world.aisles):
        if a.name in names:
            raise ScenarioError(f"world.aisles[{i}].name", f"duplicate aisle name {a.name!r}")
        names.add(a.name)
        if a.start_m == a.end_m:
            raise ScenarioError(f"world.aisles[{i}].end_m", "must differ from start_m")
    if s.world.open_area_m is not None:
        x0, y0, x1, y1 = s.world.open_area_m
        if not (0 <= x0 < x1 <= size[0] and 0 <= y0 < y1 <= size[1]):
            raise ScenarioError(
                "world.open_area_m",
                f"must be (x0, y0, x1, y1) with 0 <= x0 < x1 <= {_num(size[0])} and "
                f"0 <= y0 < y1 <= {_num(size[1])}, got {_vec(s.world.open_area_m)}",
            )


def _check_geometry(s: Scenario) -> None:
    racks, hazards = s.world.racks, s.hazards
    rack_boxes = BoxSet.from_boxes([(r.center_m, r.size_m, r.yaw_rad) for r in racks])
    inside = np.argwhere(rack_boxes.signed_distance([h.position_m for h in hazards]) < 0)
    if len(inside):
        i, j = (int(k) for k in inside[0])
        raise ScenarioError(
            f"hazards[{i}].position_m",
            f"{_vec(hazards[i].position_m)} lies inside world.racks[{j}] ({racks[j].label!r}); "
            "a disturbance source must stand in free space",
        )
    named = [
        (f"world.racks[{i}] ({r.label!r})", (r.center_m, r.size_m, r.yaw_rad))
        for i, r in enumerate(racks)
    ]
    named += [
        (f"clutter[{i}] ({c.label!r})", (c.center_m, c.size_m, c.yaw_rad))
        for i, c in enumerate(s.clutter)
    ]
    named += [
        (
            f"the body of hazards[{i}] ({h.label!r})",
            (*hazard_body(h), h.yaw_rad if h.kind != "vent" else 0.0),
        )
        for i, h in enumerate(hazards)
    ]
    obstacles = BoxSet.from_boxes([box for _, box in named])
    r, (sx, sy, sz) = s.robot.radius_m, s.world.size_m
    for key in ("start_m", "goal_m"):
        x, y, z = p = getattr(s.robot, key)
        limits = [(z < r, "the floor"), (z > sz - r, f"the ceiling z = {_num(sz)}")]
        if s.world.walls:
            limits += [(x < r, "the wall x = 0"), (x > sx - r, f"the wall x = {_num(sx)}")]
            limits += [(y < r, "the wall y = 0"), (y > sy - r, f"the wall y = {_num(sy)}")]
        hit = next((what for bad, what in limits if bad), None)
        if hit is None and named:
            dist, idx = obstacles.nearest([p])
            hit = named[int(idx[0])][0] if dist[0] < r else None
        if hit is not None:
            problem = f"robot sphere (radius_m {_num(r)}) at {_vec(p)} intersects {hit}"
            raise ScenarioError(f"robot.{key}", problem)


def register_rules(rules: Mapping[tuple[type, str], Any]) -> None:
    """Add range rules (same forms as ``_RULES``) for the dataclasses of another
    scenario schema (the corridor's, :mod:`dfm2.sim.ground.corridor_io`)."""
    _RULES.update(rules)


def table_from_dict(cls: type, data: Any) -> Any:
    """Build dataclass ``cls`` from nested plain data (types checked, no range rules);
    problems are :class:`ScenarioError` s naming the key path."""
    return _coerce_table(cls, data, "", None)


def check_table(obj: Any) -> list[tuple[str, Any]]:
    """Check a dataclass instance's types and range rules; returns the (key path,
    point) pairs its ``"world"`` rules collected, for the caller's bounds check."""
    points: _Points = []
    _coerce_table(type(obj), obj, "", points)
    return points


def validate_scenario(scenario: Scenario) -> None:
    """Raise :class:`ScenarioError` naming the key path of the first problem found.

    Checks types (tuples, finite numbers), ranges (docs/scenarios.md), points inside the
    world, hazards inside racks, and the robot's start and goal spheres against racks,
    clutter, hazard bodies, floor, ceiling and (with ``world.walls``) the walls.
    """
    points: _Points = []
    _coerce_table(Scenario, scenario, "", points)
    _check_world(scenario, points)
    _check_geometry(scenario)


# --------------------------------------------------------------------- dicts and TOML
def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Build and validate a :class:`Scenario` from nested plain data (parsed TOML/JSON)."""
    scenario = _coerce_table(Scenario, data, "", None)
    validate_scenario(scenario)
    return scenario


def scenario_to_dict(scenario: Any) -> dict[str, Any]:
    """Nested plain data (dicts, lists, floats, ints, strings); ``None`` fields omitted."""
    out: dict[str, Any] = {}
    for f in _fields(type(scenario)):
        if (v := getattr(scenario, f.name)) is None:
            continue
        if f.kind == "table":
            v = scenario_to_dict(v)
        elif f.kind in ("tables", "vec"):
            v = [scenario_to_dict(x) if f.kind == "tables" else float(x) for x in v]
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


def dump_scenario(scenario: Scenario) -> str:
    """Validate ``scenario`` and return it as TOML text (``loads_scenario`` inverts it)."""
    validate_scenario(scenario)
    return toml_dumps(scenario_to_dict(scenario), header=_HEADER)


def loads_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate TOML text; every error is prefixed by ``source``."""
    if not isinstance(text, str):
        raise ScenarioError("text", f"expected a str, got {type(text).__name__}", source)
    try:
        return scenario_from_dict(tomllib.loads(text))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("", f"invalid TOML: {exc}", source) from None
    except ScenarioError as exc:
        raise ScenarioError(exc.key_path, exc.problem, source) from None


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Read, parse and validate a scenario file; errors name the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ScenarioError("", "is not UTF-8 text", str(p)) from None
    except OSError as exc:
        raise ScenarioError("", f"cannot read ({exc.strerror or exc})", str(p)) from None
    return loads_scenario(text, source=str(p))


def save_scenario(scenario: Scenario, path: str | os.PathLike[str]) -> Path:
    """Validate and write ``scenario`` to ``path`` (via a temporary file and a rename)."""
    p, text = Path(path), dump_scenario(scenario)
    tmp = p.with_name(f".{p.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ScenarioError("", f"cannot write ({exc.strerror or exc})", str(p)) from None
    return p
