"""``dfm2 sweep`` on the tiny corridor sweep (sweeps/corridor-tiny.toml: 2 hazard
weights × 2 methods × 2 seeds, one short corridor trial per cell), in this process:
a run stopped after one cell, then killed inside the next, resumes running only the
missing cells; the folder holds every cell's run, the combined table and figures."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

import dfm2.eval.common.sweep_run as sweep_run
from dfm2.cli import main

REPO = Path(__file__).resolve().parents[3]
TINY = REPO / "sweeps" / "corridor-tiny.toml"


def _ran(out: Path) -> list[str]:
    lines = (out / "sweep.log").read_text().splitlines()
    return [line.split(" ran ", 1)[1].split(" (")[0] for line in lines if " ran " in line]


def _sweep(out: Path, *extra: str) -> int:
    return main(["sweep", str(TINY), "--out", str(out), "--workers", "1", "--quiet", *extra])


@pytest.mark.slow
def test_a_sweep_stopped_and_killed_resumes_with_only_the_missing_cells(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    out = tmp_path / "sweep"
    assert _sweep(out, "--limit", "1") == 0
    (first,) = _ran(out)
    assert first.startswith("hazard_weight=0.3,first_seed=201-")
    first_trials = (out / "cells" / first / "trials.json").stat().st_mtime_ns
    with (out / "table.csv").open() as f:
        assert [(r["cell"], r["method"]) for r in csv.DictReader(f)] == [
            (first, "dwa"),
            (first, "dwa+dfm2"),
        ]

    real = sweep_run.run_suite

    def killed(config, suite, *, out, console, quiet):  # dies inside its cell's run
        (out / "trials.json").parent.mkdir(parents=True)
        (out / "trials.json").write_text("{")
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_run, "run_suite", killed)
    with pytest.raises(KeyboardInterrupt):
        _sweep(out)
    cells = out / "cells"
    assert sorted(p.name for p in cells.iterdir()) == sorted([first, f".{_names(out)[1]}.partial"])

    monkeypatch.setattr(sweep_run, "run_suite", real)
    capsys.readouterr()
    assert _sweep(out) == 0
    assert "3 cells run, 1 finished before, 0 left" in capsys.readouterr().err
    assert _ran(out) == [first, *_names(out)[1:]]  # the first cell never ran again
    assert (cells / first / "trials.json").stat().st_mtime_ns == first_trials
    assert sorted(p.name for p in cells.iterdir()) == sorted(_names(out))  # no partial left
    log = (out / "sweep.log").read_text()
    assert "start: 4 cells, 1 finished, running 3" in log

    index = json.loads((out / "sweep.json").read_text())
    assert all(c["finished"] for c in index["cells"])
    with (out / "table.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 and {r["method"] for r in rows} == {"dwa", "dwa+dfm2"}
    for r in rows:  # each row is its cell's summary
        cell = json.loads((cells / r["cell"] / "summary.json").read_text())
        stats = cell["methods"][r["method"]]
        assert float(r["success_pct"]) == stats["success_pct"]
        assert float(r["agent.hazard_weight"]) in (0.3, 0.6)
        assert int(r["bench.first_seed"]) == cell["config"]["first_seed"]
        saved = json.loads((cells / r["cell"] / "config.json").read_text())
        assert saved["agents"]["dwa+dfm2"]["hazard_weight"] == float(r["agent.hazard_weight"])
    assert all(int(r["errors"]) == 0 for r in rows)
    for name in ("sweep-agent.hazard_weight.png", "sweep-bench.first_seed.png"):
        assert (out / name).stat().st_size > 1000
    parquet = pytest.importorskip("pyarrow.parquet").read_table(out / "table.parquet")
    assert parquet.column("cell").to_pylist() == [r["cell"] for r in rows]
    assert parquet.column("success_pct").to_pylist() == [float(r["success_pct"]) for r in rows]


def _names(out: Path) -> list[str]:
    return [c["name"] for c in json.loads((out / "sweep.json").read_text())["cells"]]
