"""The ray executor on one small local Ray runtime (2 CPUs) for the whole module:
work units as Ray tasks with the process pool's results, thread caps and progress; a
worker killed mid-trial is retried once and noted on its trial; a unit lost twice
gets error records while the others finish; a job's own exception fails the run."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
from dataclasses import dataclass
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow  # a Ray runtime's start and its workers' imports: > 10 s

from dfm2.eval.common.executors import ProcessExecutor, open_executor  # noqa: E402
from dfm2.eval.common.ray_executor import RayExecutor, local_runtime_options  # noqa: E402
from dfm2.eval.common.suite import in_method_order, lost_trials, read_trials  # noqa: E402

HERE = Path(__file__).resolve().parent
SRC = HERE.parents[2] / "src"


@pytest.fixture(scope="module", autouse=True)
def ray_runtime():
    """One local runtime for the module; the executors use it as it is. Its workers
    import this module by name, as pytest does (so its records' classes are the same)."""
    path = os.pathsep.join(p for p in (str(HERE), os.environ.get("PYTHONPATH")) if p)
    options = {**local_runtime_options(2), "object_store_memory": 80 * 1024**2}
    ray.init(**options, runtime_env={"env_vars": {"PYTHONPATH": path}})
    yield
    ray.shutdown()


@dataclass(frozen=True)
class Rec:
    method: str
    trial: int
    seed: int
    outcome: str
    score: float
    wall_time_s: float
    error: str | None = None
    worker_lost: str | None = None


def unit_job(
    method: str, trials: tuple[int, ...], die_at: int | None, marker: str | None, *, report=None
) -> list[Rec]:
    """Trial t of ``method`` scores 10·len(method) + t. At trial ``die_at`` the worker
    process dies: once if ``marker`` names a file (made on the way out), else always."""
    out = []
    for t in trials:
        if t == die_at and (marker is None or not os.path.exists(marker)):
            if marker is not None:
                Path(marker).touch()
            os._exit(1)
        r = Rec(method, t, 1 + t, "goal", 10.0 * len(method) + t, 0.0)
        out.append(r)
        if report is not None:
            report(r)
    return out


def failing_job(method: str, trials: tuple[int, ...], *, report=None) -> list[Rec]:
    raise ValueError(f"{method}: bad trial")


def lost_units(args, done, reason):
    method, trials = args[0], args[1]
    return lost_trials(Rec, [(method, t) for t in trials], done, 1, reason)


def worker_facts(_: int) -> tuple[str, str | None, int]:
    from threadpoolctl import threadpool_info

    import dfm2

    blas = [p["num_threads"] for p in threadpool_info()]
    return dfm2.__file__, os.environ.get("OMP_NUM_THREADS"), max(blas, default=1)


def test_tasks_import_this_checkout_and_cap_their_threads() -> None:
    with RayExecutor(workers=2) as ex:
        facts = ex.map(worker_facts, [0, 1])
    threads = max(1, (os.cpu_count() or 1) // 2)
    for path, omp, blas in facts:
        assert Path(path).resolve().is_relative_to(SRC.resolve()), path
        assert (omp, blas) == (str(threads), threads)


def test_a_worker_killed_mid_trial_is_retried_once_and_noted_on_that_trial(tmp_path) -> None:
    marker = tmp_path / "died-once"
    jobs = [("bb", (0, 1, 2), 1, str(marker)), ("a", (0, 1), None, None)]
    seen: list[Rec] = []
    with open_executor(_Config("ray")) as ex:
        results = ex.run(unit_job, jobs, seen.append, lost_units)
    assert marker.exists()  # the first attempt died in trial 1 of "bb"
    with ProcessExecutor(1) as ex:
        serial = ex.run(unit_job, [(m, ts, None, None) for m, ts, _d, _k in jobs])
    got = in_method_order(results, ("a", "bb"))
    noted = {(r.method, r.trial): r.worker_lost for r in got if r.worker_lost}
    assert list(noted) == [("bb", 1)]
    assert "WorkerCrashedError" in noted["bb", 1] and "ran again" in noted["bb", 1]
    plain = [dataclasses.replace(r, worker_lost=None) for r in got]
    assert plain == in_method_order(serial, ("a", "bb"))
    # progress saw every trial once (the retry's repeat of trial 0 is not passed on)
    assert sorted((r.method, r.trial) for r in seen) == sorted((r.method, r.trial) for r in got)
    assert [r.worker_lost is not None for r in seen if r.method == "bb"] == [False, True, False]


def test_a_unit_lost_twice_reports_its_unfinished_trials_and_the_others_finish() -> None:
    jobs = [("boom", (0, 1, 2), 1, None), ("a", (0, 1), None, None)]
    seen: list[Rec] = []
    with RayExecutor(workers=2) as ex:
        results = ex.run(unit_job, jobs, seen.append, lost_units)
    by = {(r.method, r.trial): r for r in results}
    assert sorted(by) == [("a", 0), ("a", 1), ("boom", 0), ("boom", 1), ("boom", 2)]
    assert by["boom", 0].outcome == "goal" and by["a", 1].score == 11.0
    lost, skipped = by["boom", 1], by["boom", 2]
    assert lost.outcome == skipped.outcome == "error"
    assert lost.error.startswith("WorkerLostError: worker lost 2 times (WorkerCrashedError")
    assert skipped.error.startswith("WorkerLostError: not run: the worker of its work unit")
    assert lost.seed == 2 and skipped.seed == 3
    assert len(seen) == len(results)


def test_a_jobs_own_exception_fails_the_run() -> None:
    with RayExecutor(workers=2) as ex, pytest.raises(ValueError, match="a: bad trial"):
        ex.run(failing_job, [("a", (0,))], None, lost_units)


@dataclass(frozen=True)
class _Config:
    executor: str
    workers: int = 2
    address: str | None = None


def test_the_tiny_sweep_gives_the_same_tables_and_trials_on_both_executors(
    tmp_path, monkeypatch
) -> None:
    """2 hazard weights × 2 methods × 2 seeds (sweeps/corridor-tiny.toml): on the
    process executor in this process (its cells one after the other) and on Ray, two
    cells at a time."""
    from dfm2.cli import main

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    tiny = HERE.parents[2] / "sweeps" / "corridor-tiny.toml"
    for executor, workers in (("process", "1"), ("ray", "2")):
        args = ["sweep", str(tiny), "--out", str(tmp_path / executor), "--workers", workers]
        assert main([*args, "--executor", executor, "--quiet"]) == 0
    tables = {e: (tmp_path / e / "table.csv").read_text() for e in ("process", "ray")}
    assert tables["ray"] == tables["process"]
    assert len(tables["ray"].splitlines()) == 1 + 8
    with (tmp_path / "ray" / "table.csv").open() as f:
        assert {(r["errors"], r["success_pct"]) for r in csv.DictReader(f)} == {("0", "100.0")}
    cells = sorted(p.name for p in (tmp_path / "ray" / "cells").iterdir())
    assert len(cells) == 4
    for name in cells:
        trials = {}
        for e in ("process", "ray"):
            rows = read_trials(tmp_path / e / "cells" / name)
            trials[e] = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]
            config = json.loads((tmp_path / e / "cells" / name / "config.json").read_text())
            assert config["settings"]["executor"] == e
        assert json.dumps(trials["ray"]) == json.dumps(trials["process"])
        assert [t["outcome"] for t in trials["ray"]] == ["goal", "goal"]
