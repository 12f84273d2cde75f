"""Running a sweep (:mod:`.sweep_spec`) into its folder, resuming where it stopped.

The folder::

    sweep.toml            the sweep file as last run
    sweep.json            every cell: folder name, the fields it sets, its swept values
    sweep.log             one line per cell run (and per sweep started), appended
    cells/<cell>/         one bench run folder per finished cell (config.json,
                          summary.json, trials.json, table.md, figures)
    table.csv, table.parquet, table.md   the combined table: one row per (cell, method)
    sweep-<field>.png     per swept field: success and a metric against its values

A cell runs into ``cells/.<cell>.partial`` and is renamed to ``cells/<cell>`` once its
run folder is complete, so a cell folder is always finished: an interrupted sweep
run again skips those and runs the rest (a partial folder left by a kill is run
again). Every cell runs on one executor kept open for the whole sweep
(:func:`~dfm2.eval.common.executors.shared_executor`), several cells at once when
it has a pool of workers (a cell with a carried library is one work unit per
method: alone it would leave the other workers idle).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import shutil
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console

from dfm2._files import write_text_atomic
from dfm2.eval.common.cli import run_suite
from dfm2.eval.common.executors import shared_executor
from dfm2.eval.common.figures import plot_sweep
from dfm2.eval.common.sweep_fields import SweepTarget
from dfm2.eval.common.sweep_spec import Cell, Sweep

FORMAT = "dfm2-sweep"


@dataclass(frozen=True)
class SweepRun:
    """What one ``run_sweep`` did: the cells it ran and skipped (finished before), those
    left for later (``limit``), and the combined rows of every finished cell."""

    ran: tuple[str, ...]
    skipped: tuple[str, ...]
    left: tuple[str, ...]
    rows: tuple[dict[str, Any], ...]


def run_sweep(
    sweep: Sweep,
    target: SweepTarget,
    out: Path,
    *,
    console: Console,
    limit: int | None = None,
    cells_at_once: int | None = None,
    quiet: bool = False,
) -> SweepRun:
    """Run the cells of ``sweep`` not finished in ``out`` yet (at most ``limit`` of
    them; None: all), each a bench run of ``target.suite``, up to ``cells_at_once``
    of them at once on the shared executor (None: as many as the cells' workers; one
    at a time without a pool); then write the combined table and the figures over
    every finished cell."""
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 0):
        raise ValueError(f"--limit: must be an integer >= 0, got {limit!r}")
    cells_dir = out / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "sweep.toml", sweep.text)
    finished = [c.name for c in sweep.cells if _finished(cells_dir / c.name)]
    todo = [c for c in sweep.cells if c.name not in finished]
    stop = len(todo) if limit is None else limit
    now, left = todo[:stop], todo[stop:]
    _write_index(out, sweep, finished)
    _log(out, f"start: {len(sweep.cells)} cells, {len(finished)} finished, running {len(now)}")
    ran: list[str] = []
    if now:
        first = now[0].config
        with shared_executor(first.executor, first.workers, first.address) as executor:
            at_once = cells_at_once if cells_at_once is not None else first.workers
            at_once = max(1, min(at_once, len(now))) if executor.parallel else 1
            for cell, wall in _run_cells(now, target, cells_dir, console, quiet, at_once):
                ran.append(cell.name)
                if not quiet:
                    n = len(finished) + len(ran)
                    console.print(
                        f"cell {n}/{len(sweep.cells)} done: {cell.name}",
                        markup=False,
                        soft_wrap=True,
                    )
                _log(out, f"ran {cell.name} (wall {wall:.0f} s)")
                _write_index(out, sweep, [*finished, *ran])
                write_table(out, combined_rows(sweep, target, cells_dir))
    rows = combined_rows(sweep, target, cells_dir)
    write_table(out, rows)
    plot_fields(out, sweep, target, rows)
    return SweepRun(tuple(ran), tuple(finished), tuple(c.name for c in left), tuple(rows))


def _run_cells(
    cells: Sequence[Cell],
    target: SweepTarget,
    cells_dir: Path,
    console: Console,
    quiet: bool,
    at_once: int,
) -> Iterator[tuple[Cell, float]]:
    """(cell, its wall [s]) as each of ``cells`` finishes: one after the other here
    (with its progress bar), or ``at_once`` in threads sharing the executor."""
    if at_once == 1:
        for cell in cells:
            if not quiet:
                console.print(f"cell: {cell.name}", markup=False, soft_wrap=True)
            yield cell, _run_cell(cell, target, cells_dir, console, quiet)
        return
    with ThreadPoolExecutor(at_once, thread_name_prefix="sweep-cell") as threads:
        futures = {threads.submit(_run_cell, c, target, cells_dir, console, True): c for c in cells}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        except BaseException:
            threads.shutdown(wait=False, cancel_futures=True)
            raise


def _run_cell(
    cell: Cell, target: SweepTarget, cells_dir: Path, console: Console, quiet: bool
) -> float:
    """Run one cell into its partial folder, then move it into place; its wall [s]."""
    final = cells_dir / cell.name
    partial = cells_dir / f".{cell.name}.partial"
    if partial.exists():  # a run killed before it finished
        shutil.rmtree(partial)
    t0 = time.perf_counter()
    run_suite(cell.config, target.suite, out=partial, console=console, quiet=quiet)
    if final.exists():
        raise ValueError(f"{final}: exists but holds no complete bench run; move it away")
    os.replace(partial, final)
    return time.perf_counter() - t0


def _finished(folder: Path) -> bool:
    """Whether ``folder`` holds a finished cell (a cell folder only appears once its
    run is complete; one without a summary was not made by a sweep)."""
    if not folder.exists():
        return False
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise ValueError(
            f"{folder}: a cell folder without a readable summary.json; move it away "
            "(finished cells are never overwritten)"
        ) from None
    return isinstance(summary, dict) and "methods" in summary


def combined_rows(sweep: Sweep, target: SweepTarget, cells_dir: Path) -> list[dict[str, Any]]:
    """One row per (finished cell, method): the cell, its swept values, the method, its
    trials, successes, success rate, errors and each metric's mean and std."""
    rows = []
    for cell in sweep.cells:
        path = cells_dir / cell.name / "summary.json"
        if not path.exists():
            continue
        summary = json.loads(path.read_text(encoding="utf-8"))
        for method, stats in summary["methods"].items():
            row: dict[str, Any] = {"cell": cell.name}
            row.update(cell.columns.get(method, {}))
            trials = int(stats["trials"])
            pct = float(stats[target.success_key])
            row.update(
                method=method,
                trials=trials,
                successes=round(trials * pct / 100.0),
                **{target.success_key: pct},
                errors=int(stats.get("errors", 0)),
            )
            for key, _title in target.metrics:
                row[f"{key}_mean"] = float(stats[key]["mean"])
                row[f"{key}_std"] = float(stats[key]["std"])
            rows.append(row)
    return rows


def write_table(out: Path, rows: Sequence[dict[str, Any]]) -> None:
    """table.csv, table.md and (with pyarrow) table.parquet of the combined ``rows``;
    a list value (``bench.methods``) is written as its JSON text."""
    if not rows:
        return
    columns = list(dict.fromkeys(k for r in rows for k in r))
    flat = [{k: _cell_value(r.get(k)) for k in columns} for r in rows]
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(flat)
    write_text_atomic(out / "table.csv", text.getvalue())
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_shown(r[k]) for k in columns) + " |" for r in flat]
    write_text_atomic(out / "table.md", "\n".join(lines) + "\n")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return
    table = pa.table({k: _arrow_column([r[k] for r in flat]) for k in columns})
    partial = out / ".table.parquet.partial"
    pq.write_table(table, partial)
    os.replace(partial, out / "table.parquet")


def _cell_value(value: Any) -> Any:
    return json.dumps(value) if isinstance(value, list | dict) else value


def _shown(value: Any) -> str:
    if isinstance(value, float):
        return "–" if math.isnan(value) else f"{value:.4g}"
    return "" if value is None else str(value)


def _arrow_column(values: list[Any]) -> list[Any]:
    """One type per column: numbers stay numbers (ints become floats beside floats),
    a column of mixed kinds becomes text."""
    kinds = {type(v) for v in values if v is not None}
    if kinds <= {int, float} and float in kinds:
        return [None if v is None else float(v) for v in values]
    if len(kinds) > 1:
        return [None if v is None else str(v) for v in values]
    return values


def plot_fields(
    out: Path, sweep: Sweep, target: SweepTarget, rows: Sequence[dict[str, Any]]
) -> list[Path]:
    """``sweep-<field>.png`` for every swept field but the methods: one line per
    method of each figure metric against the field's values, pooled over the cells
    that set the field (their trials together)."""
    titles = dict(target.metrics) | {target.success_key: "Success (%)"}
    sets = {c.name: c.sets for c in sweep.cells}
    paths = []
    for key in sweep.swept:
        if key == "bench.methods":
            continue
        mine = [r for r in rows if key in sets.get(r["cell"], ())]
        values = list(dict.fromkeys(json.dumps(r[key]) for r in mine))
        if not values:
            continue
        if all(isinstance(json.loads(v), int | float) for v in values):
            values.sort(key=json.loads)
        summaries = {
            v: {"methods": _pooled([r for r in mine if json.dumps(r[key]) == v], target)}
            for v in values
        }
        metrics = [(k, titles.get(k, k)) for k in target.figure_metrics]
        path = out / f"sweep-{re.sub(r'[^A-Za-z0-9._-]', '_', key)}.png"
        paths.append(
            plot_sweep(path, summaries, metrics, xlabel=key, title=f"{sweep.suite} sweep: {key}")
        )
    return paths


def _pooled(rows: Sequence[dict[str, Any]], target: SweepTarget) -> dict[str, dict[str, float]]:
    """Per method: the success rate over all ``rows``' trials, and each metric's mean
    over their successful trials."""
    out: dict[str, dict[str, float]] = {}
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        trials = sum(r["trials"] for r in mine)
        stats = {target.success_key: 100.0 * sum(r["successes"] for r in mine) / max(trials, 1)}
        for key, _title in target.metrics:
            pairs = [(r[f"{key}_mean"], r["successes"]) for r in mine]
            pairs = [(m, n) for m, n in pairs if n > 0 and math.isfinite(m)]
            weight = sum(n for _m, n in pairs)
            stats[key] = sum(m * n for m, n in pairs) / weight if weight else math.nan
        out[method] = stats
    return out


def _write_index(out: Path, sweep: Sweep, finished: Sequence[str]) -> None:
    done = set(finished)
    doc = {
        "format": FORMAT,
        "suite": sweep.suite,
        "source": str(sweep.source),
        "swept": list(sweep.swept),
        "cells": [
            {"name": c.name, "sets": list(c.sets), "columns": c.columns, "finished": c.name in done}
            for c in sweep.cells
        ],
    }
    write_text_atomic(out / "sweep.json", json.dumps(doc, indent=1))


def _log(out: Path, line: str) -> None:
    with (out / "sweep.log").open("a", encoding="utf-8") as f:
        f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {line}\n")
