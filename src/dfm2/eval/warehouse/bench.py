"""The warehouse benchmark (§VI, Table III): every method on the same random trials.

One trial = one freshly generated warehouse (seed = ``first_seed + trial``) whose
mission traverses one aisle end to end (start in the open area, goal 1 m before the
rack ends, ≈ 30 m). For each method the agent first flies the calibration flight
in the same world with its hazards switched off (§III-A), then the mission. Every
method sees the same seeds. Trials run in worker processes.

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

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dfm2._checks import check_number_fields
from dfm2.eval.common.executors import open_executor
from dfm2.eval.common.perception import check_perception, with_perception
from dfm2.eval.common.run_config import RunConfig, suite_config, suite_run_config
from dfm2.eval.common.suite import (
    at_resolution,
    check_suite_config,
    failed_trial,
    in_method_order,
    lost_trials,
    suite_summary,
    world_config,
    write_suite_run,
)
from dfm2.eval.common.workers import finite_stat
from dfm2.eval.warehouse.outcomes import crash_site, outcome_breakdown, outcome_table

DEFAULT_METHODS = (
    "droan-gl",
    "pro-active",
    "pro-active-avoid",
    "dfm2-avoid-1.5",
    "dfm2-avoid-2.5",
    "dfm2",
    "dfm2-anticipative",
)


@dataclass(frozen=True)
class BenchConfig:
    """trials: random warehouses; methods: registered agent names; split: the worlds'
    split, ``"test"`` (reported results) or ``"tune"`` (development; docs/bench.md
    "Protocol"); first_seed: seed of trial 0 (None: the split's first, 1 or 100 001;
    every trial's seed must lie in the split); workers: processes; resolution:
    camera (width, height) [px]; camera_backend: draw every trial's frames with this
    ``CameraSpec.backend`` (None: the scenarios' own, ``raycast`` by default);
    scenario_file: fly this scenario instead of generated warehouses (its seed
    varies per trial); calibration_s: calibration flight length; library_mode:
    "carry" (default: a learning method's library carries over its trials in
    order, within one worker — the experience the danger library is for) or
    "fresh" (every trial starts with an empty library; docs/bench.md);
    cruise_speed_mps: every method's (and the calibration flight's) planner top speed
    (None: the agents' default 1.5 m/s; docs/bench.md has the paper's ≈ 1 m/s);
    perception: every agent's simulated perception preset (``oracle``, ``realistic``,
    ``harsh``; None: each agent's own encoder settings, ``realistic`` by default);
    agents: saved agent configs by method (``AgentConfig.to_dict()``, from a run's
    config.json): a method listed here is built from it, not from the registry;
    record_dir: write every trial's mission as a ROS 2 bag under this folder,
    ``<method>/trial-<k>`` (docs/rosbag.md; None: no recording); rerun_dir: the same
    as rerun recordings, ``<method>/trial-<k>.rrd`` (docs/rerun.md); executor: what
    runs the trials, ``"process"`` (this machine's worker processes) or ``"ray"`` (Ray
    tasks; :mod:`dfm2.eval.common.executors`); address: the Ray cluster to run on
    (None: a local Ray runtime; only with ``executor="ray"``); world: overrides of the
    warehouse generator's :class:`~dfm2.sim.drone.warehouse.WarehouseConfig` fields
    (``{"hazards_per_aisle": (1, 1)}``; not with a scenario file).
    """

    trials: int = 25
    methods: tuple[str, ...] = DEFAULT_METHODS
    first_seed: int | None = None
    workers: int = max(1, os.cpu_count() or 1)
    resolution: tuple[int, int] = (240, 180)
    camera_backend: str | None = None
    scenario_file: str | None = None
    calibration_s: float = 10.0
    library_mode: str = "carry"
    cruise_speed_mps: float | None = None
    perception: str | None = None
    agents: dict[str, Any] = field(default_factory=dict)
    record_dir: str | None = None
    rerun_dir: str | None = None
    split: str = "test"
    executor: str = "process"
    address: str | None = None
    world: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from dfm2.sim.drone.warehouse import WarehouseConfig

        check_suite_config(self)
        check_perception(self.perception)
        world_config(WarehouseConfig, self)
        check_number_fields(self, ("calibration_s",), strict=True)
        for flag, folder in (("--record", self.record_dir), ("--rerun", self.rerun_dir)):
            if folder is not None and Path(folder).exists():
                raise ValueError(f"{flag}: {folder} exists; recordings are never overwritten")
        v = self.cruise_speed_mps
        if v is not None and not (isinstance(v, int | float) and 0.0 < v <= 5.0):
            raise ValueError(f"cruise_speed_mps: must be in (0, 5] m/s or None, got {v!r}")

    @property
    def agent_overrides(self) -> dict[str, Any]:
        """AgentConfig fields every agent of the run gets (the calibration's too)."""
        if self.cruise_speed_mps is None:
            return {}
        return {"cruise_speed_mps": float(self.cruise_speed_mps)}


@dataclass(frozen=True)
class TrialResult:
    """One method on one trial; worker_lost: set when the worker running it was lost
    and its work unit ran again (:mod:`dfm2.eval.common.ray_executor`)."""

    method: str
    trial: int
    seed: int
    outcome: str
    arrival_time_s: float
    path_length_m: float
    cum_disturbance_m: float
    norm_cum_disturbance_cm: float
    crash_label: str | None
    wall_time_s: float
    events: int = 0
    library_entries: int = 0
    library: list[str] = field(default_factory=list)
    trajectory_xy: list[list[float]] = field(default_factory=list)
    error: str | None = None
    cum_tracking_error_m: float = float("nan")
    theta_m: float = float("nan")
    crash_site: str | None = None
    worker_lost: str | None = None

    @property
    def success(self) -> bool:
        """Reached the goal."""
        return self.outcome == "goal"


def trial_scenario(config: BenchConfig, trial: int):
    """The scenario of one trial (a generated warehouse, or the given file)."""
    from dfm2.sim.drone.scenario_io import load_scenario
    from dfm2.sim.drone.warehouse import WarehouseConfig, generate

    seed = config.first_seed + trial
    if config.scenario_file:
        scenario = load_scenario(config.scenario_file)
    else:
        scenario = generate(seed, world_config(WarehouseConfig, config))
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
