"""The warehouse benchmark (§VI, Table III): every method on the same random trials.

One trial = one freshly generated warehouse (seed = ``first_seed + trial``) whose
mission traverses one aisle end to end (start in the open area, goal 1 m before the
rack ends, ≈ 30 m). For each method the agent first flies the calibration flight
in the same world with its hazards switched off (§III-A), then the mission. Every
method sees the same seeds. Trials run on the config's executor (worker processes
or Ray tasks; :mod:`dfm2.eval.common.executors`). Settings and records:
:mod:`dfm2.eval.warehouse.config`.

Metrics (docs/bench.md):
* survival (%): trials that reached the goal without a collision or timeout;
* on successful trials — arrival time T_arr (s), path length L_path (m),
  cumulative disturbance D = ∫ (ν(t) − θ)⁺ dt, with ν the distance from the plan
  position the agent committed to and θ its calibrated noise-floor threshold
  (reported in m: metre-seconds pushed off-plan beyond the noise floor), and
  normalised cumulative disturbance D / T_arr in cm; the raw ∫ ν dt is kept as
  ``cum_tracking_error_m``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dfm2.eval.common.executors import open_executor
from dfm2.eval.common.perception import with_perception
from dfm2.eval.common.run_config import RunConfig, suite_config, suite_run_config
from dfm2.eval.common.suite import (
    at_resolution,
    failed_trial,
    in_method_order,
    lost_trials,
    suite_summary,
    world_config,
    write_suite_run,
)
from dfm2.eval.common.workers import finite_stat
from dfm2.eval.warehouse.config import DEFAULT_METHODS, BenchConfig, TrialResult
from dfm2.eval.warehouse.outcomes import crash_site, outcome_breakdown, outcome_table

__all__ = ["DEFAULT_METHODS", "BenchConfig", "TrialResult", "run_bench", "summarise", "write_run"]


def trial_scenario(config: BenchConfig, trial: int):
    """The scenario of one trial (a generated warehouse, or the given file)."""
    from dfm2.sim.drone.scenario_io import load_scenario
    from dfm2.sim.drone.warehouse import generate

    seed = config.first_seed + trial
    if config.scenario_file:
        scenario = load_scenario(config.scenario_file)
    else:
        scenario = generate(seed, world_config(config.world_type(), config))
    return at_resolution(scenario, config.resolution, config.camera_backend), seed


def run_trial(
    method: str,
    trial: int,
    config: BenchConfig,
    *,
    agent: Any = None,
    world: Any = None,
    calibration: Any = None,
) -> TrialResult:
    """Calibrate (unless ``calibration`` is given), then fly the mission of ``trial``
    with ``method`` (a given agent keeps its danger library from earlier trials; a
    given world is reused)."""
    from dfm2.eval.warehouse.mission import MissionOutputs, fly_mission
    from dfm2.sim.drone.world import DroneWorld

    t0 = time.perf_counter()
    scenario, seed = trial_scenario(config, trial)
    own_world = world is None
    outputs = None
    world = DroneWorld() if own_world else world
    try:
        agent = agent if agent is not None else make_bench_agent(config, method)
        bag = _trial_path(config.record_dir, method, trial)
        rrd = _trial_path(config.rerun_dir, method, trial, ".rrd")
        outputs = MissionOutputs(bag, rrd, world.scene_truth)
        run = fly_mission(
            world, agent, scenario, seed, config.calibration_s, calibration, outputs.on_step
        )
        res = run.result
        summary = agent.summary()
        outputs.finish(summary)
        site = None
        if res.outcome == "crash":
            site = crash_site(run.position_m, [h.position_m for h in scenario.hazards])
        return TrialResult(
            method=method,
            trial=trial,
            seed=seed,
            outcome=res.outcome,
            arrival_time_s=res.duration_s,
            path_length_m=res.path_length_m,
            cum_disturbance_m=run.cum_disturbance_m,
            norm_cum_disturbance_cm=100.0 * run.cum_disturbance_m / max(res.duration_s, 1e-9),
            crash_label=res.crash_label,
            wall_time_s=time.perf_counter() - t0,
            events=len(summary.get("events", [])),
            library_entries=len(summary.get("library", [])),
            library=[e["description"] for e in summary.get("library", [])],
            trajectory_xy=np.round(run.position_m[1::5, :2], 3).tolist(),
            cum_tracking_error_m=run.cum_tracking_error_m,
            theta_m=run.theta_m,
            crash_site=site,
        )
    except Exception as exc:  # a broken trial is reported, never hides the others
        wall = time.perf_counter() - t0
        return failed_trial(
            TrialResult, exc, method=method, trial=trial, seed=seed, wall_time_s=wall
        )
    finally:
        if outputs is not None:
            outputs.close()
        if own_world:
            world.close()


def _trial_path(folder: str | None, method: str, trial: int, suffix: str = "") -> Path | None:
    """``folder/<method>/trial-<k><suffix>`` (its method folder created), or None."""
    if folder is None:
        return None
    path = Path(folder) / method / f"trial-{trial:03d}{suffix}"
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def calibrate_trials(config: BenchConfig, trials: Sequence[int]) -> dict[int, Any]:
    """{trial: Calibration or None}: each trial's calibration flight, flown once
    (:func:`~dfm2.eval.warehouse.mission.calibrate_nominal`; it does not depend on the method)."""
    from dfm2.eval.warehouse.mission import calibrate_nominal
    from dfm2.sim.drone.world import DroneWorld

    world = DroneWorld()
    try:
        out = {}
        for t in trials:
            scenario, seed = trial_scenario(config, t)
            out[t] = calibrate_nominal(
                world, scenario, seed, config.calibration_s, config.agent_overrides
            )
        return out
    finally:
        world.close()


def run_job(
    methods: Sequence[str],
    trials: Sequence[int],
    config: BenchConfig,
    calibrations: dict[int, Any] | None = None,
    *,
    report: Callable[[TrialResult], None] | None = None,
) -> list[TrialResult]:
    """``methods`` × ``trials`` in one world, trial by trial.

    Each trial's θ comes from ``calibrations`` (see :func:`calibrate_trials`), or
    from its calibration flight flown here, once for all ``methods``.
    ``library_mode="fresh"``: every method flies every trial with a new agent.
    ``"carry"``: one agent per method flies the trials in order, so its danger
    library grows from trial to trial.
    """
    from dfm2.eval.warehouse.mission import calibrate_nominal
    from dfm2.sim.drone.world import DroneWorld

    world = DroneWorld()
    carry = config.library_mode == "carry"
    extra = config.agent_overrides
    agents = {m: make_bench_agent(config, m) for m in methods} if carry else {}
    out = []
    try:
        for t in trials:
            if calibrations is not None and t in calibrations:
                calibration = calibrations[t]
            else:
                scenario, seed = trial_scenario(config, t)
                calibration = calibrate_nominal(world, scenario, seed, config.calibration_s, extra)
            for m in methods:
                r = run_trial(
                    m, t, config, agent=agents.get(m), world=world, calibration=calibration
                )
                out.append(r)
                if report is not None:
                    report(r)
    finally:
        world.close()
    return out


def agent_config(config: BenchConfig, method: str) -> Any:
    """The resolved :class:`~dfm2.agent.AgentConfig` ``method`` flies in this run: its
    saved config (``config.agents``) or the registry's, with the run's overrides
    (cruise speed; a carried library; the perception preset)."""
    from dfm2.agent import AgentConfig, method_config

    saved = config.agents.get(method)
    base = AgentConfig.from_dict(saved) if saved is not None else method_config(method)
    carry = {"library_mode": "carry"} if config.library_mode == "carry" else {}
    resolved = base.with_overrides(**config.agent_overrides, **carry)
    return with_perception(resolved, config.perception, method)


def make_bench_agent(config: BenchConfig, method: str) -> Any:
    """A new agent for ``method`` with :func:`agent_config`."""
    from dfm2.agent import ExperienceAgent

    return ExperienceAgent(agent_config(config, method))


def run_config(config: BenchConfig) -> RunConfig:
    """The run folder's config.json: the bench settings and every method's resolved
    agent config (``dfm2 bench --config`` reads it back)."""
    return suite_run_config("bench warehouse", config, agent_config)


def config_from_file(saved: RunConfig, **settings: Any) -> BenchConfig:
    """The :class:`BenchConfig` of a saved run, ``settings`` replacing its own."""
    return suite_config(BenchConfig, saved, **settings)


def _learns(config: BenchConfig, method: str) -> bool:
    """Whether a method's danger library grows (its slow loop runs); a method this
    process does not know is assumed to learn."""
    from dfm2.agent import METHODS

    if method not in METHODS and method not in config.agents:
        return True
    return agent_config(config, method).slow_loop


def bench_jobs(config: BenchConfig) -> list[tuple[tuple[str, ...], tuple[int, ...]]]:
    """The work units (methods, trials): with a carried library each *learning*
    method's trials run in order in one job (deterministic growth of its library),
    queued first; everything else is one job per trial with those methods."""
    trials = tuple(range(config.trials))
    chained: list[str] = []
    if config.library_mode == "carry":
        chained = [m for m in config.methods if _learns(config, m)]
    rest = tuple(m for m in config.methods if m not in chained)
    return [((m,), trials) for m in chained] + ([(rest, (t,)) for t in trials] if rest else [])


def run_bench(
    config: BenchConfig, progress: Callable[[TrialResult], None] | None = None
) -> list[TrialResult]:
    """Every (method, trial) pair, on the config's executor (in parallel when workers
    > 1); ``progress`` is called once per finished trial. With a carried library the
    calibration flights are flown first, in parallel, and shared by the methods."""
    jobs = bench_jobs(config)
    n = max(1, config.workers)
    with open_executor(config, min(n, max(len(jobs), config.trials))) as runner:
        cal = None
        if config.library_mode == "carry":
            chunks = [range(config.trials)[i::n] for i in range(n)]
            cal = {}
            for part in runner.map(calibrate_trials, [config] * len(chunks), chunks):
                cal.update(part)
        units = [(m, ts, config, cal) for m, ts in jobs]
        results = runner.run(run_job, units, progress, lost_job)
    return in_method_order(results, config.methods)


def lost_job(args: tuple[Any, ...], done: list[TrialResult], reason: str) -> list[TrialResult]:
    """The error records of a :func:`run_job` work unit ``args`` whose worker was lost
    for good: its (method, trial) pairs not ``done``, in the order it flies them."""
    methods, trials, config = args[0], args[1], args[2]
    units = [(m, t) for t in trials for m in methods]
    return lost_trials(TrialResult, units, done, config.first_seed, reason)


def summarise(
    results: Sequence[TrialResult], config: BenchConfig, wall_time_s: float
) -> dict[str, Any]:
    """The JSON summary: per method survival and metrics on successful trials."""
    return suite_summary("warehouse", results, config, wall_time_s, _method_stats)


def _method_stats(rs: list[TrialResult], ok: list[TrialResult]) -> dict[str, Any]:
    return {
        "survival_pct": 100.0 * len(ok) / max(len(rs), 1),
        "arrival_time_s": finite_stat([r.arrival_time_s for r in ok]),
        "path_length_m": finite_stat([r.path_length_m for r in ok]),
        "cum_disturbance_m": finite_stat([r.cum_disturbance_m for r in ok]),
        "norm_cum_disturbance_cm": finite_stat([r.norm_cum_disturbance_cm for r in ok]),
        "cum_tracking_error_m": finite_stat([r.cum_tracking_error_m for r in ok]),
        "trials": len(rs),
        "crashes": sum(r.outcome == "crash" for r in rs),
        "errors": sum(r.outcome == "error" for r in rs),
        **outcome_breakdown(rs),
    }


def write_run(
    directory: Path,
    results: Sequence[TrialResult],
    summary: dict[str, Any],
    configs: dict[str, Any] | None = None,
) -> Path:
    """Write summary.json, trials.json (with ``configs``: every method's resolved agent
    config), table.md and figures into ``directory``."""
    from dfm2.eval.warehouse.figures import plot_bench

    return write_suite_run(directory, results, summary, markdown_table, plot_bench, configs)


def mean_std(method_summary: dict[str, Any], key: str) -> str:
    """ "mean ± std" of metric ``key`` of one method's summary, with 3 decimals for
    the cumulative disturbance (a learning method's is a few centimetres) and 2 for
    the others."""
    stat = method_summary[key]
    digits = 3 if key == "cum_disturbance_m" else 2
    return f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"


def markdown_table(summary: dict[str, Any]) -> str:
    """Table III as Markdown (mean ± std on successful trials)."""
    head = (
        "| Method | Arrival T (s) ↓ | Path L (m) ↓ | Survival (%) ↑ | Cum. dist. (m) ↓ "
        "| Norm. cum. dist. (cm) ↓ |\n|---|---|---|---|---|---|\n"
    )
    rows = []
    for m, s in summary["methods"].items():
        cells = [mean_std(s, k) for k in ("arrival_time_s", "path_length_m")]
        cells.append(f"{s['survival_pct']:.1f}")
        cells += [mean_std(s, k) for k in ("cum_disturbance_m", "norm_cum_disturbance_cm")]
        rows.append(f"| {m} | " + " | ".join(cells) + " |")
    return head + "\n".join(rows) + "\n\nHow the trials ended:\n\n" + outcome_table(summary)
