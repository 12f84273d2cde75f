"""Sweep files (``dfm2 sweep SWEEP.toml``): a grid, or several, or a list of cells
over the config fields of the agents, the world generator and the bench; each cell
is one bench run. The format (docs/bench.md, "Sweeps")::

    suite = "warehouse"            # or "corridor" (default warehouse)
    max_cells = 200                # optional: refuse more cells (default MAX_CELLS)

    [bench]                        # settings every cell shares: bench config fields
    trials = 5
    split = "tune"
    methods = ["droan-gl", "dfm2"]

    [world]                        # world-generator fields every cell shares
    [agent]                        # agent config fields (dotted paths) every method gets

    [grid]                         # every combination of these values: one cell each
    "agent.hazard.kappa" = [1.0, 2.0]
    "bench.first_seed" = [201, 211]

    [[cells]]                      # and/or cells one by one
    "bench.methods" = "pro-active"
    "agent.hazard.gaussian_weight" = 0.5

A field is named ``bench.<field>``, ``world.<field>`` or ``agent.<path>`` (a dotted
path or a leaf name unique in the agent's config tree, applied to every method of
the cell); ``bench.methods`` takes a method name or a list of them. ``[[grid]]``
gives several grids (their cells together); cells whose resolved configs are equal
are one cell. This module reads and checks a file against a suite's
:class:`SweepTarget` into :class:`Cell` s, every problem named by file and key;
:mod:`.sweep_run` runs them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dfm2.agent.config_tree import resolve
from dfm2.eval.common.cli import parse_resolution
from dfm2.eval.common.run_config import RunConfig
from dfm2.eval.common.sweep_fields import NAMESPACES, SweepTarget, checked_value

MAX_CELLS = 200
"""Cells a sweep file may make unless it says ``max_cells`` (a typo in a grid must
not start thousands of missions)."""
TOP_KEYS = ("suite", "description", "max_cells", "bench", "world", "agent", "grid", "cells")
RUN_SETTINGS = ("workers", "executor", "address")
"""Settings of how a cell runs, not of what it runs: not part of a cell's identity."""


@dataclass(frozen=True)
class Cell:
    """One bench run of a sweep. name: its folder (``<set values>-<identity>``);
    sets: the fields its definition sets, as written (``agent.hazard.kappa``);
    config: its suite config; run_config: its resolved config.json; columns: method →
    {every swept field: its value in this cell}, as run."""

    name: str
    sets: tuple[str, ...]
    config: Any
    run_config: RunConfig
    columns: dict[str, dict[str, Any]] = field(default_factory=dict)


@dataclass(frozen=True)
class Sweep:
    """A read sweep file: source path, suite name, cells in file order, the swept
    fields (in order of first appearance) and the file's text."""

    source: Path
    suite: str
    cells: tuple[Cell, ...]
    swept: tuple[str, ...]
    text: str


def read_sweep(
    path: str | Path,
    targets: Mapping[str, SweepTarget],
    *,
    workers: int,
    executor: str = "process",
    address: str | None = None,
) -> Sweep:
    """The sweep of file ``path`` for the suites ``targets`` (by name), its cells run
    by ``executor`` with ``workers`` (and ``address``); every problem is a
    ``ValueError`` naming the file and the key."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
        doc = tomllib.loads(text)
    except OSError as exc:
        raise ValueError(f"{p}: cannot read ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: not valid TOML ({exc})") from None
    try:
        return _sweep(
            p, text, doc, targets, {"workers": workers, "executor": executor, "address": address}
        )
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def _sweep(
    path: Path,
    text: str,
    doc: dict[str, Any],
    targets: Mapping[str, SweepTarget],
    run: dict[str, Any],
) -> Sweep:
    unknown = sorted(set(doc) - set(TOP_KEYS))
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown key; a sweep file has {list(TOP_KEYS)}")
    suite = doc.get("suite", "warehouse")
    if suite not in targets:
        raise ValueError(f"suite: one of {sorted(targets)}, got {suite!r}")
    target = targets[suite]
    limit = doc.get("max_cells", MAX_CELLS)
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ValueError(f"max_cells: must be an integer >= 1, got {limit!r}")
    fixed: dict[str, Any] = {}
    for ns in NAMESPACES:
        table = _table(doc, ns)
        for key, value in _flat(table, ns).items():
            fixed[key] = checked_value(target, key, value, ns)
    definitions = _definitions(doc, target, fixed, limit)
    if not definitions:
        raise ValueError(
            "grid: no cells; give a [grid] of fields with lists of values, or [[cells]]"
        )
    cells: dict[str, Cell] = {}
    for where, values in definitions:
        cell = _cell(target, suite, fixed, values, run, where)
        key = cell.name.rsplit("-", 1)[1]  # its identity: equal configs are one cell
        known = cells.get(key)
        sets = tuple(dict.fromkeys([*(known.sets if known else ()), *cell.sets]))
        cells[key] = dataclasses.replace(known or cell, sets=sets)
    swept = tuple(dict.fromkeys(k for _w, values in definitions for k in values))
    out = tuple(_with_columns(target, c, swept) for c in cells.values())
    return Sweep(path, suite, out, swept, text)


def _table(doc: Mapping[str, Any], key: str) -> dict[str, Any]:
    value = doc.get(key, {})
    if not isinstance(value, Mapping):
        raise ValueError(f"{key}: must be a table ([{key}]), got {value!r}")
    return dict(value)


def _flat(table: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """{"prefix.a.b": value} of a table, nested tables (TOML's dotted keys) joined;
    a key given twice (``"hazard.kappa"`` and ``hazard.kappa``) is refused."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        items = _flat(value, name).items() if isinstance(value, Mapping) else [(name, value)]
        for k, v in items:
            if k in out:
                raise ValueError(f"{k}: given twice")
            out[k] = v
    return out


def _definitions(
    doc: Mapping[str, Any], target: SweepTarget, fixed: Mapping[str, Any], limit: int
) -> list[tuple[str, dict[str, Any]]]:
    """(where, {field: value}) of every cell the grids and cell lists define."""
    grids = doc.get("grid", [])
    grids = [grids] if isinstance(grids, Mapping) else grids
    if not isinstance(grids, list) or not all(isinstance(g, Mapping) for g in grids):
        raise ValueError("grid: must be a table ([grid]) or tables ([[grid]])")
    listed = doc.get("cells", [])
    if not isinstance(listed, list) or not all(isinstance(c, Mapping) for c in listed):
        raise ValueError("cells: must be tables ([[cells]])")
    out: list[tuple[str, dict[str, Any]]] = []
    for g, grid in enumerate(grids):
        where = "grid" if len(grids) == 1 else f"grid[{g}]"
        axes = _axes(grid, where, target, fixed)
        count = math.prod(len(v) for v in axes.values())
        if len(out) + count > limit:
            raise ValueError(
                f"{where}: {len(out) + count} cells, more than max_cells = {limit} "
                f"(default MAX_CELLS = {MAX_CELLS}); set max_cells in the file to allow it"
            )
        for combo in itertools.product(*axes.values()):
            out.append((where, dict(zip(axes, combo, strict=True))))
    for c, cell in enumerate(listed):
        where = f"cells[{c}]"
        values = _flat(cell, "")
        if not values:
            raise ValueError(f"{where}: empty; give the fields this cell sets")
        values = {k: checked_value(target, k, v, where, fixed) for k, v in values.items()}
        out.append((where, values))
        if len(out) > limit:
            raise ValueError(
                f"{where}: more than max_cells = {limit} cells "
                f"(default MAX_CELLS = {MAX_CELLS}); set max_cells in the file to allow it"
            )
    return out


def _axes(
    grid: Mapping[str, Any], where: str, target: SweepTarget, fixed: Mapping[str, Any]
) -> dict[str, list[Any]]:
    axes: dict[str, list[Any]] = {}
    for key, values in _flat(grid, "").items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{where}.{key!r}: needs a non-empty list of values, got {values!r}")
        checked = [checked_value(target, key, v, where, fixed) for v in values]
        repeats = [v for i, v in enumerate(checked) if v in checked[:i]]
        if repeats:
            raise ValueError(f"{where}.{key!r}: {repeats[0]!r} is given twice")
        axes[key] = checked
    if not axes:
        raise ValueError(f"{where}: empty; give fields with lists of values")
    return axes


def _cell(
    target: SweepTarget,
    suite: str,
    fixed: Mapping[str, Any],
    values: Mapping[str, Any],
    run: Mapping[str, Any],
    where: str,
) -> Cell:
    """The cell of ``values`` over ``fixed``: its suite config, built and checked now
    (before anything runs), and its resolved run config."""
    merged = {**fixed, **values}
    part = {
        ns: {k.partition(".")[2]: v for k, v in merged.items() if k.startswith(f"{ns}.")}
        for ns in NAMESPACES
    }
    defaults = target.suite.defaults
    settings: dict[str, Any] = {
        "trials": defaults.trials,
        "methods": defaults.methods,
        "resolution": parse_resolution(defaults.resolution),
        **part["bench"],
        **run,
    }
    label = _label(values)
    try:
        unknown = [m for m in settings["methods"] if m not in target.methods()]
        if unknown:
            raise ValueError(f"bench.methods: unknown {unknown}; known: {sorted(target.methods())}")
        agents = {
            m: target.registry_config(m).with_overrides(part["agent"]).to_dict()
            for m in settings["methods"]
        }
        config = target.suite.config_type(**settings, world=part["world"], agents=agents)
    except ValueError as exc:
        raise ValueError(f"{where}: cell {label}: {exc}") from None
    resolved = target.suite.run_config(config)
    return Cell(f"{label}-{identity(suite, resolved)}", tuple(values), config, resolved)


def identity(suite: str, run_config: RunConfig) -> str:
    """Ten hex digits of a hash of what a cell runs: its suite, settings (all but
    :data:`RUN_SETTINGS`) and resolved agents — the same cell on any executor."""
    settings = {k: v for k, v in run_config.settings.items() if k not in RUN_SETTINGS}
    doc = {"suite": suite, "settings": settings, "agents": run_config.agents}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:10]


def _label(values: Mapping[str, Any]) -> str:
    """A folder-safe, short name of a cell's values (``kappa=2.0,first_seed=201``)."""
    parts = []
    for key, value in values.items():
        shown = "+".join(map(str, value)) if isinstance(value, tuple) else str(value)
        parts.append(f"{key.rsplit('.', 1)[-1]}={shown}")
    text = re.sub(r"[^A-Za-z0-9._=,+-]", "_", ",".join(parts))[:60]
    return text or "cell"


def _with_columns(target: SweepTarget, cell: Cell, swept: tuple[str, ...]) -> Cell:
    """``cell`` with its value of every swept field per method, read from what it runs."""
    columns = {}
    for method, agent in cell.run_config.agents.items():
        row = {}
        for key in swept:
            ns, _, rest = key.partition(".")
            if ns == "bench":
                row[key] = cell.run_config.settings.get(rest)
            elif ns == "world":
                row[key] = cell.config.world.get(rest, _default(target.world_type, rest))
            else:
                row[key] = _agent_value(target, method, agent, rest)
        columns[method] = json.loads(json.dumps(row))
    return dataclasses.replace(cell, columns=columns)


def _default(cls: type, name: str) -> Any:
    return getattr(cls(), name)


def _agent_value(target: SweepTarget, method: str, agent: Mapping[str, Any], key: str) -> Any:
    """The value of agent field ``key`` (a dotted path or a unique leaf name) in
    ``method``'s resolved config dict ``agent``."""
    node: Any = agent
    for part in resolve(target.registry_config(method), key).split("."):
        node = node[part]
    return node
