"""The corridor benchmark (Table IV): config, summary, table, and a tiny end-to-end run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from dfm2.cli import main
from dfm2.eval.common.suite import read_trials
from dfm2.eval.corridor.bench import corridor_jobs, markdown_table, summarise_corridor
from dfm2.eval.corridor.config import CorridorBenchConfig, CorridorTrialResult


def _r(method: str, trial: int, deg: float, outcome: str = "goal") -> CorridorTrialResult:
    return CorridorTrialResult(
        method, trial, trial + 1, outcome, 40.0, 25.0, 0.7 - deg / 100, 0.004 + deg / 1e4,
        deg, 0.004, 0.1, 1.0,
    )  # fmt: skip


def test_summary_uses_successful_trials_and_pairs_the_same_seeds() -> None:
    cfg = CorridorBenchConfig(trials=3)
    results = [
        _r("dwa", 0, 10.0), _r("dwa", 1, 12.0), _r("dwa", 2, 99.0, "crash"),
        _r("dwa+dfm2", 0, 6.0), _r("dwa+dfm2", 1, 13.0), _r("dwa+dfm2", 2, 5.0),
    ]  # fmt: skip
    s = summarise_corridor(results, cfg, 1.0)
    assert s["suite"] == "corridor" and s["trials"] == 3
    dwa, dfm2 = s["methods"]["dwa"], s["methods"]["dwa+dfm2"]
    assert dwa["success_pct"] == pytest.approx(200 / 3) and dfm2["success_pct"] == 100.0
    assert dwa["degradation_time_s"]["mean"] == pytest.approx(11.0)  # the crash is excluded
    assert dfm2["degradation_time_s"]["mean"] == pytest.approx(8.0)
    assert set(dwa) >= {"inlier_ratio", "cov_trace", "degradation_time_s", "success_pct"}
    assert set(dwa["inlier_ratio"]) == {"mean", "std"}
    p = s["paired"]
    assert p["trials"] == 2 and p["degradation_time_s"]["better_in"] == 1
    assert p["degradation_time_s"]["mean_difference"] == pytest.approx(-1.5)
    table = markdown_table(s)
    assert "| Method | Inlier ratio ↑ | Cov. trace ↓ | Degradation time (s) ↓ |" in table
    assert "| dwa+dfm2 | **" in table  # best inlier ratio in bold
    json.dumps(s)  # JSON-able


def test_jobs_and_bad_configs_name_the_field() -> None:
    carry = CorridorBenchConfig(trials=3)
    assert corridor_jobs(carry) == [("dwa", (0, 1, 2)), ("dwa+dfm2", (0, 1, 2))]
    fresh = CorridorBenchConfig(trials=2, library_mode="fresh")
    assert len(corridor_jobs(fresh)) == 4
    for bad, key in (
        ({"trials": 0}, "trials"),
        ({"first_seed": 0}, "first_seed"),
        ({"library_mode": "sometimes"}, "library_mode"),
        ({"methods": ("dwa", "droan-gl")}, "methods"),
        ({"methods": ()}, "methods"),
        ({"calibration_s": -1.0}, "calibration_s"),
    ):
        with pytest.raises(ValueError, match=f"^{key}:"):
            CorridorBenchConfig(**bad)


def test_cli_refuses_unknown_corridor_methods(capsys) -> None:
    assert main(["bench", "--suite", "corridor", "--methods", "dfm2", "--trials", "1"]) == 2
    assert "--methods: unknown ['dfm2']" in capsys.readouterr().err


@pytest.mark.slow
def test_tiny_corridor_bench_end_to_end(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    out = tmp_path / "run"
    code = main(
        ["bench", "--suite", "corridor", "--trials", "2", "--resolution", "64x48",
         "--workers", "2", "--out", str(out), "--json"]
    )  # fmt: skip
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["suite"] == "corridor" and summary["trials"] == 2
    assert set(summary["methods"]) == {"dwa", "dwa+dfm2"}
    for s in summary["methods"].values():
        for key in ("inlier_ratio", "cov_trace", "degradation_time_s"):
            assert math.isfinite(s[key]["mean"]) and math.isfinite(s[key]["std"])
    trials = read_trials(out)
    for m, s in summary["methods"].items():  # success counts the trials that reached the goal
        goals = sum(t["outcome"] == "goal" for t in trials if t["method"] == m)
        assert s["success_pct"] == pytest.approx(100.0 * goals / 2)
    assert sorted((t["method"], t["trial"]) for t in trials) == [
        ("dwa", 0), ("dwa", 1), ("dwa+dfm2", 0), ("dwa+dfm2", 1)
    ]  # fmt: skip
    assert all(t["error"] is None for t in trials), [t["error"] for t in trials]
    assert all(0.0 < t["inlier_ratio"] < 1.0 and t["cov_trace"] > 0 for t in trials)
    assert all(t["theta"] > 0 for t in trials)
    # same seeds: the calibration runs are identical, so is θ
    by = {(t["method"], t["trial"]): t for t in trials}
    assert by["dwa", 0]["theta"] == pytest.approx(by["dwa+dfm2", 0]["theta"])
    assert "| dwa+dfm2 |" in (out / "table.md").read_text()
    for png in ("metrics.png", "trajectories.png", "cov_trace.png"):
        assert (out / png).stat().st_size > 1000
    assert json.loads((out / "summary.json").read_text())["config"]["library_mode"] == "carry"
