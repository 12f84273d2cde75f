"""The warehouse benchmark: metric aggregation, the table, and a tiny end-to-end run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from dfm2.cli import main
from dfm2.eval.common.suite import read_trials
from dfm2.eval.warehouse.bench import (
    BenchConfig,
    TrialResult,
    markdown_table,
    run_config,
    summarise,
    trial_scenario,
)


def _trial(method: str, trial: int, outcome: str, t: float, d: float) -> TrialResult:
    return TrialResult(
        method, trial, trial + 1, outcome, t, 30.0 + trial, d, 100 * d / t, None, 1.0
    )


def test_summary_counts_survival_over_all_trials_and_metrics_over_successes() -> None:
    cfg = BenchConfig(trials=3, methods=("a", "b"), workers=1)
    results = [
        _trial("a", 0, "goal", 30.0, 3.0),
        _trial("a", 1, "goal", 32.0, 5.0),
        _trial("a", 2, "crash", 10.0, 9.0),
        _trial("b", 0, "crash", 5.0, 1.0),
        _trial("b", 1, "timeout", 90.0, 1.0),
        _trial("b", 2, "goal", 31.0, 2.0),
    ]
    s = summarise(results, cfg, wall_time_s=12.0)
    a, b = s["methods"]["a"], s["methods"]["b"]
    assert a["survival_pct"] == pytest.approx(200 / 3) and b["survival_pct"] == pytest.approx(
        100 / 3
    )
    assert a["arrival_time_s"]["mean"] == pytest.approx(31.0)
    assert a["cum_disturbance_m"]["std"] == pytest.approx(1.0)
    assert a["crashes"] == 1 and b["crashes"] == 1
    table = markdown_table(s)
    assert "| a | 31.00 ± 1.00 |" in table and "| b |" in table
    assert "| 4.000 ± 1.000 |" in table  # D keeps 3 decimals: a learner's is centimetres
    json.dumps(s)


def test_jobs_carry_a_methods_trials_in_order_or_share_a_trials_calibration() -> None:
    from dfm2.eval.warehouse.bench import bench_jobs

    carry = BenchConfig(trials=3, methods=("a", "b"), workers=2, library_mode="carry")
    assert bench_jobs(carry) == [(("a",), (0, 1, 2)), (("b",), (0, 1, 2))]
    fresh = BenchConfig(trials=2, methods=("a", "b"), workers=2, library_mode="fresh")
    assert bench_jobs(fresh) == [(("a", "b"), (0,)), (("a", "b"), (1,))]
    mixed = BenchConfig(trials=2, methods=("droan-gl", "dfm2", "pro-active"), library_mode="carry")
    assert bench_jobs(mixed) == [  # only a learning method needs its trials in order
        (("dfm2",), (0, 1)),
        (("droan-gl", "pro-active"), (0,)),
        (("droan-gl", "pro-active"), (1,)),
    ]


def test_bad_configs_name_the_field() -> None:
    with pytest.raises(ValueError, match="^first_seed:"):
        BenchConfig(first_seed=0)
    with pytest.raises(ValueError, match="^library_mode:"):
        BenchConfig(library_mode="sometimes")
    for bad in (0.0, -1.0, float("nan"), "1"):
        with pytest.raises(ValueError, match="^cruise_speed_mps:"):
            BenchConfig(cruise_speed_mps=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^camera_backend: one of raycast, tinyrenderer"):
        BenchConfig(camera_backend="povray")
    assert BenchConfig().agent_overrides == {}
    assert BenchConfig(cruise_speed_mps=1.0).agent_overrides == {"cruise_speed_mps": 1.0}


@pytest.mark.slow
def test_tiny_end_to_end_bench_gives_finite_metrics_and_a_table(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    methods = "droan-gl,pro-active,pro-active-avoid,dfm2-avoid-1.5,dfm2-avoid-2.5,dfm2"
    code = main(
        [
            "bench",
            "--trials",
            "2",
            "--methods",
            methods,
            "--resolution",
            "96x72",
            "--workers",
            "2",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["suite"] == "warehouse" and summary["trials"] == 2
    assert set(summary["methods"]) == set(methods.split(","))
    doc = json.loads((out / "trials.json").read_text())
    trials = read_trials(out)
    assert trials == doc["trials"] and set(doc["configs"]) == set(methods.split(","))
    assert sorted((t["method"], t["trial"]) for t in trials) == sorted(
        (m, i) for m in methods.split(",") for i in (0, 1)
    )
    assert all(t["error"] is None for t in trials), [t["error"] for t in trials]
    for t in trials:
        assert math.isfinite(t["path_length_m"]) and math.isfinite(t["cum_disturbance_m"])
    assert "| dfm2 |" in (out / "table.md").read_text()
    assert (out / "metrics.png").stat().st_size > 1000
    # the default: learning methods carry their library over the trials
    assert json.loads((out / "summary.json").read_text())["config"]["library_mode"] == "carry"


def test_the_camera_backend_reaches_every_trial_and_the_run_config(tmp_path: Path) -> None:
    config = BenchConfig(trials=2, camera_backend="tinyrenderer", resolution=(64, 48))
    assert {trial_scenario(config, k)[0].camera.backend for k in (0, 1)} == {"tinyrenderer"}
    assert trial_scenario(BenchConfig(), 0)[0].camera.backend == "raycast"
    assert run_config(config).settings["camera_backend"] == "tinyrenderer"


def _sleep_after_watchdog(fake_parent: int) -> None:
    import time

    from dfm2.eval.common.workers import exit_with_parent

    exit_with_parent(fake_parent, poll_s=0.1)
    time.sleep(30)


def test_a_worker_exits_when_its_parent_is_gone() -> None:
    import multiprocessing
    import os

    # the pid given is not the child's parent, as after the bench was killed
    proc = multiprocessing.get_context("spawn").Process(
        target=_sleep_after_watchdog, args=(os.getpid() + 10**6,)
    )
    proc.start()
    proc.join(timeout=20)
    assert proc.exitcode == 1  # ended by the watchdog, not by the 30 s sleep


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--cruise-speed", "0"], "cruise_speed_mps"),
        (["--suite", "corridor", "--cruise-speed", "1.0"], "--cruise-speed"),
    ],
)
def test_bench_rejects_a_bad_cruise_speed(tmp_path: Path, capsys, args, message) -> None:
    assert main(["bench", "--trials", "1", "--out", str(tmp_path / "x"), *args]) == 2
    assert message in capsys.readouterr().err


def test_collect_passes_progress_and_keeps_results_when_the_queue_is_lost() -> None:
    import queue as queue_module
    from concurrent.futures import Future

    from dfm2.eval.common.workers import collect, finite_stat

    done_a, done_b = Future(), Future()
    done_a.set_result([1, 2])
    done_b.set_result([3])
    reports = queue_module.Queue()
    for r in ("t0", "t1"):
        reports.put(r)
    seen: list[str] = []
    assert sorted(collect([done_a, done_b], reports, seen.append)) == [1, 2, 3]
    assert seen == ["t0", "t1"]

    class LostManager:
        def empty(self) -> bool:
            raise EOFError("manager gone")

    assert collect([done_a], LostManager(), seen.append) == [1, 2]
    assert finite_stat([1.0, float("nan"), 3.0]) == {"mean": 2.0, "std": 1.0}
    assert all(math.isnan(v) for v in finite_stat([float("nan")]).values())
