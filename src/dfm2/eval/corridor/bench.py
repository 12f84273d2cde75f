"""The corridor benchmark (§VII, Table IV): ``dwa`` vs ``dwa+dfm2`` on the wheeled robot.

One trial = one generated corridor (seed = ``first_seed + trial``; or the given
scenario file, its seed varied per trial) driven by each method after its
calibration run (:mod:`dfm2.eval.corridor.mission`); every method sees the same
seeds. Library modes (docs/corridor.md): ``"carry"`` (default) — a method's agent
drives its trials in order and keeps its danger library, so ``dwa+dfm2`` meets
sheets it has learned in earlier trials (the paper's setting: the robot has met
bedsheets before); ``"fresh"`` — every trial starts with an empty library and
``dwa+dfm2`` can only learn from the first sheet of a corridor for the later ones.
Trials run on the config's executor (:mod:`dfm2.eval.common.executors`; one job
per method with a carried library, one per (method, trial) otherwise).

Metrics on successful trials (mean ± std): inlier ratio ↑, covariance trace Tr(Σ)
↓, degradation time (s, Tr(Σ) above θ) ↓; success (%) on all trials.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dfm2.eval.common.executors import open_executor
from dfm2.eval.common.run_config import RunConfig, suite_run_config
from dfm2.eval.common.suite import (
    failed_trial,
    in_method_order,
    lost_trials,
    outcome_counts,
    suite_summary,
    write_suite_run,
)
from dfm2.eval.common.workers import finite_stat
from dfm2.eval.corridor.config import (
    METRIC_KEYS,
    CorridorBenchConfig,
    CorridorTrialResult,
    ground_agent_config,
    trial_scenario,
)


def run_trial(
    method: str, trial: int, config: CorridorBenchConfig, *, agent: Any = None, world: Any = None
) -> CorridorTrialResult:
    """Calibrate, then drive trial ``trial`` with ``method`` (a given agent keeps its
    library from earlier trials; a given world is reused). Never raises: a broken
    trial is reported with outcome "error"."""
    from dfm2.agent.ground.agent import GroundAgent
    from dfm2.eval.corridor.mission import drive_corridor
    from dfm2.sim.ground.world import GroundWorld

    t0 = time.perf_counter()
    seed = config.first_seed + trial
    own = world is None
    world = GroundWorld() if own else world
    try:
        scenario, seed = trial_scenario(config, trial)
        agent = agent if agent is not None else GroundAgent(ground_agent_config(config, method))
        run = drive_corridor(world, agent, scenario, seed, config.calibration_s)
        summary = agent.summary()
        res = run.result
        return CorridorTrialResult(
            method=method,
            trial=trial,
            seed=seed,
            outcome=res.outcome,
            duration_s=res.duration_s,
            path_length_m=res.path_length_m,
            inlier_ratio=run.inlier_ratio,
            cov_trace=run.cov_trace,
            degradation_time_s=run.degradation_time_s,
            theta=run.theta,
            max_pose_error_m=res.max_pose_error_m,
            wall_time_s=time.perf_counter() - t0,
            events=len(summary.get("events", [])),
            library=[e["description"] for e in summary.get("library", [])],
            trajectory_xy=np.round(run.log["true_pose"][::5, :2], 3).tolist(),
            cov_trace_trace=np.round(run.log["cov_trace"][::2], 5).tolist(),
        )
    except Exception as exc:  # one broken trial must not hide the others
        wall = time.perf_counter() - t0
        return failed_trial(
            CorridorTrialResult, exc, method=method, trial=trial, seed=seed, wall_time_s=wall
        )
    finally:
        if own:
            world.close()


def run_trials(
    method: str,
    trials: Sequence[int],
    config: CorridorBenchConfig,
    *,
    report: Callable[[CorridorTrialResult], None] | None = None,
) -> list[CorridorTrialResult]:
    """``method`` on ``trials`` in order in one world; with ``library_mode="carry"``
    one agent drives them all (its library grows), else a new agent per trial."""
    from dfm2.agent.ground.agent import GroundAgent
    from dfm2.sim.ground.world import GroundWorld

    world = GroundWorld()
    carry = config.library_mode == "carry"
    agent = GroundAgent(ground_agent_config(config, method)) if carry else None
    out = []
    try:
        for t in trials:
            out.append(run_trial(method, t, config, agent=agent, world=world))
            if report is not None:
                report(out[-1])
    finally:
        world.close()
    return out


def corridor_jobs(config: CorridorBenchConfig) -> list[tuple[str, tuple[int, ...]]]:
    """Work units: each method's trials in one job with a carried library, else one
    job per (method, trial)."""
    trials = tuple(range(config.trials))
    if config.library_mode == "carry":
        return [(m, trials) for m in config.methods]
    return [(m, (t,)) for t in trials for m in config.methods]


def run_corridor_bench(
    config: CorridorBenchConfig, progress: Callable[[CorridorTrialResult], None] | None = None
) -> list[CorridorTrialResult]:
    """Every (method, trial) pair, on the config's executor (in parallel when workers
    > 1); ``progress`` is called once per finished trial."""
    jobs = corridor_jobs(config)
    with open_executor(config, min(config.workers, len(jobs))) as runner:
        units = [(m, ts, config) for m, ts in jobs]
        results = runner.run(run_trials, units, progress, lost_corridor_job)
    return in_method_order(results, config.methods)


def lost_corridor_job(
    args: tuple[Any, ...], done: list[CorridorTrialResult], reason: str
) -> list[CorridorTrialResult]:
    """The error records of a :func:`run_trials` work unit ``args`` whose worker was
    lost for good: its trials not ``done``."""
    method, trials, config = args[0], args[1], args[2]
    units = [(method, t) for t in trials]
    return lost_trials(CorridorTrialResult, units, done, config.first_seed, reason)


def summarise_corridor(
    results: Sequence[CorridorTrialResult], config: CorridorBenchConfig, wall_time_s: float
) -> dict[str, Any]:
    """The JSON summary: per method the Table IV metrics on successful trials, and the
    paired per-trial differences (:func:`_paired`)."""
    paired = _paired(results, config)
    return suite_summary("corridor", results, config, wall_time_s, _method_stats, paired=paired)


def _method_stats(rs: list[CorridorTrialResult], ok: list[CorridorTrialResult]) -> dict[str, Any]:
    stats = {k: finite_stat([getattr(r, k) for r in ok]) for k in METRIC_KEYS}
    stats.update(
        success_pct=100.0 * len(ok) / max(len(rs), 1),
        trials=len(rs),
        outcomes=outcome_counts(rs),
        events=finite_stat([r.events for r in ok]),
        max_pose_error_m=finite_stat([r.max_pose_error_m for r in ok]),
        duration_s=finite_stat([r.duration_s for r in ok]),
        errors=sum(r.outcome == "error" for r in rs),
    )
    return stats


def _paired(results: Sequence[CorridorTrialResult], config: CorridorBenchConfig) -> dict[str, Any]:
    """Per-trial differences of the last method against the first, on trials both
    completed: how often it was better, and the mean difference."""
    if len(config.methods) < 2:
        return {}
    a, b = config.methods[0], config.methods[-1]
    by = {(r.method, r.trial): r for r in results}
    pairs = [
        (by[a, t], by[b, t])
        for t in range(config.trials)
        if (a, t) in by and (b, t) in by and by[a, t].success and by[b, t].success
    ]
    out: dict[str, Any] = {"baseline": a, "method": b, "trials": len(pairs)}
    for k in METRIC_KEYS:
        d = np.array([getattr(y, k) - getattr(x, k) for x, y in pairs])
        better = d > 0 if k == "inlier_ratio" else d < 0
        out[k] = {
            "mean_difference": float(d.mean()) if d.size else float("nan"),
            "better_in": int(np.count_nonzero(better)),
        }
    return out


def markdown_table(summary: dict[str, Any]) -> str:
    """Table IV as Markdown (mean ± std on successful trials, best in bold)."""
    head = (
        "| Method | Inlier ratio ↑ | Cov. trace ↓ | Degradation time (s) ↓ | Success (%) ↑ |\n"
        "|---|---|---|---|---|\n"
    )
    ms = summary["methods"]
    best = {}
    for k in METRIC_KEYS:
        vals = {m: s[k]["mean"] for m, s in ms.items() if np.isfinite(s[k]["mean"])}
        if vals:
            best[k] = (max if k == "inlier_ratio" else min)(vals, key=vals.get)
    rows = []
    for m, s in ms.items():
        cells = []
        for k, fmt in zip(
            METRIC_KEYS, ("{:.3f} ± {:.3f}", "{:.4f} ± {:.4f}", "{:.2f} ± {:.2f}"), strict=True
        ):
            text = fmt.format(s[k]["mean"], s[k]["std"])
            cells.append(f"**{text}**" if best.get(k) == m and len(ms) > 1 else text)
        cells.append(f"{s['success_pct']:.1f}")
        rows.append(f"| {m} | " + " | ".join(cells) + " |")
    return head + "\n".join(rows) + "\n"


def run_config(config: CorridorBenchConfig) -> RunConfig:
    """The run folder's config.json: the bench settings and every method's resolved
    agent config (``dfm2 bench --suite corridor --config`` reads it back)."""
    return suite_run_config("bench corridor", config, ground_agent_config)


def write_corridor_run(
    directory: Path,
    results: Sequence[CorridorTrialResult],
    summary: dict[str, Any],
    configs: dict[str, Any] | None = None,
) -> Path:
    """Write summary.json, trials.json (with ``configs``: every method's resolved agent
    config), table.md and figures into ``directory``."""
    from dfm2.eval.corridor.figures import plot_corridor_bench

    return write_suite_run(
        directory, results, summary, markdown_table, plot_corridor_bench, configs
    )
