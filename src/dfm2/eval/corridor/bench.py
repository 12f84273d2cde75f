"""The corridor benchmark (§VII, Table IV): ``dwa`` vs ``dwa+dfm2`` on the wheeled robot.

One trial = one generated corridor (seed = ``first_seed + trial``; or the given
scenario file, its seed varied per trial) driven by each method after its
calibration run (:mod:`dfm2.eval.corridor.mission`); every method sees the same
seeds. Library modes (docs/corridor.md): ``"carry"`` (default) — a method's agent
drives its trials in order and keeps its danger library, so ``dwa+dfm2`` meets
sheets it has learned in earlier trials (the paper's setting: the robot has met
bedsheets before); ``"fresh"`` — every trial starts with an empty library and
``dwa+dfm2`` can only learn from the first sheet of a corridor for the later ones.
Trials run in spawn-context worker processes (one job per method with a carried
library, one per (method, trial) otherwise).

Metrics on successful trials (mean ± std): inlier ratio ↑, covariance trace Tr(Σ)
↓, degradation time (s, Tr(Σ) above θ) ↓; success (%) on all trials.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from dfm2.eval.common.workers import collect, finite_stat, spawn_pool

CORRIDOR_METHODS = ("dwa", "dwa+dfm2")
METRIC_KEYS = ("inlier_ratio", "cov_trace", "degradation_time_s")


@dataclass(frozen=True)
class CorridorBenchConfig:
    """trials: corridors; methods: ground-agent names; first_seed: seed of trial 0
    (≥ 1); workers: processes; resolution: camera (width, height) [px];
    scenario_file: drive this corridor file in every trial; calibration_s: length of
    the calibration run [s]; library_mode: ``"carry"`` or ``"fresh"`` (module
    docstring)."""

    trials: int = 40
    methods: tuple[str, ...] = CORRIDOR_METHODS
    first_seed: int = 1
    workers: int = max(1, os.cpu_count() or 1)
    resolution: tuple[int, int] = (160, 120)
    scenario_file: str | None = None
    calibration_s: float = 10.0
    library_mode: str = "carry"

    def __post_init__(self) -> None:
        from dfm2.agent.ground.agent import GROUND_METHODS

        if isinstance(self.trials, bool) or int(self.trials) != self.trials or self.trials < 1:
            raise ValueError(f"trials: must be an integer >= 1, got {self.trials!r}")
        if self.first_seed < 1:
            raise ValueError(f"first_seed: must be >= 1, got {self.first_seed}")
        if self.library_mode not in ("fresh", "carry"):
            raise ValueError(f"library_mode: 'fresh' or 'carry', got {self.library_mode!r}")
        if not self.methods:
            raise ValueError("methods: need at least one method")
        unknown = [m for m in self.methods if m not in GROUND_METHODS]
        if unknown:
            raise ValueError(f"methods: unknown {unknown}; known: {sorted(GROUND_METHODS)}")
        if not (np.isfinite(self.calibration_s) and self.calibration_s > 0):
            raise ValueError(f"calibration_s: must be > 0, got {self.calibration_s!r}")


@dataclass(frozen=True)
class CorridorTrialResult:
    """One method on one trial (metrics of the mission, see the module docstring)."""

    method: str
    trial: int
    seed: int
    outcome: str
    duration_s: float
    path_length_m: float
    inlier_ratio: float
    cov_trace: float
    degradation_time_s: float
    theta: float
    max_pose_error_m: float
    wall_time_s: float
    events: int = 0
    library: list[str] = field(default_factory=list)
    trajectory_xy: list[list[float]] = field(default_factory=list)
    cov_trace_trace: list[float] = field(default_factory=list)
    error: str | None = None

    @property
    def success(self) -> bool:
        """Reached the goal (and truly there)."""
        return self.outcome == "goal"


def trial_scenario(config: CorridorBenchConfig, trial: int) -> tuple[Any, int]:
    """(scenario, seed) of one trial, camera at the configured resolution."""
    from dfm2.sim.ground.corridor_gen import generate_corridor
    from dfm2.sim.ground.corridor_io import load_corridor

    seed = config.first_seed + trial
    sc = load_corridor(config.scenario_file) if config.scenario_file else generate_corridor(seed)
    w, h = config.resolution
    return replace(sc, camera=replace(sc.camera, width_px=w, height_px=h)), seed


def run_trial(
    method: str, trial: int, config: CorridorBenchConfig, *, agent: Any = None, world: Any = None
) -> CorridorTrialResult:
    """Calibrate, then drive trial ``trial`` with ``method`` (a given agent keeps its
    library from earlier trials; a given world is reused). Never raises: a broken
    trial is reported with outcome "error"."""
    from dfm2.agent.ground.agent import make_ground_agent
    from dfm2.eval.corridor.mission import drive_corridor
    from dfm2.sim.ground.world import GroundWorld

    t0 = time.perf_counter()
    seed = config.first_seed + trial
    own = world is None
    world = GroundWorld() if own else world
    try:
        scenario, seed = trial_scenario(config, trial)
        agent = agent if agent is not None else make_ground_agent(method)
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
        nan = float("nan")
        return CorridorTrialResult(
            method, trial, seed, "error", nan, nan, nan, nan, nan, nan, nan,
            time.perf_counter() - t0, error=f"{type(exc).__name__}: {exc}",
        )  # fmt: skip
    finally:
        if own:
            world.close()


def run_trials(
    method: str,
    trials: Sequence[int],
    config: CorridorBenchConfig,
    report: Callable[[CorridorTrialResult], None] | None = None,
) -> list[CorridorTrialResult]:
    """``method`` on ``trials`` in order in one world; with ``library_mode="carry"``
    one agent drives them all (its library grows), else a new agent per trial."""
    from dfm2.agent.ground.agent import make_ground_agent
    from dfm2.sim.ground.world import GroundWorld

    world = GroundWorld()
    carry = config.library_mode == "carry"
    agent = make_ground_agent(method, library_mode="carry") if carry else None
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


def _job(args: tuple[str, tuple[int, ...], CorridorBenchConfig, Any]) -> list[CorridorTrialResult]:
    method, trials, config, queue = args

    def report(r: CorridorTrialResult) -> None:
        with contextlib.suppress(OSError, EOFError):  # progress channel gone: keep working
            queue.put(r)

    return run_trials(method, trials, config, report=report)


def run_corridor_bench(
    config: CorridorBenchConfig, progress: Callable[[CorridorTrialResult], None] | None = None
) -> list[CorridorTrialResult]:
    """Every (method, trial) pair, in spawn-context worker processes when workers > 1
    (a forked child of a process holding torch threads can deadlock)."""
    jobs = corridor_jobs(config)
    results: list[CorridorTrialResult] = []
    if config.workers <= 1:
        for method, trials in jobs:
            results += run_trials(method, trials, config, report=progress)
    else:
        with spawn_pool(min(config.workers, len(jobs))) as (pool, queue):
            futures = [pool.submit(_job, (m, ts, config, queue)) for m, ts in jobs]
            results = collect(futures, queue, progress)
    order = {m: i for i, m in enumerate(config.methods)}
    return sorted(results, key=lambda r: (order[r.method], r.trial))


def summarise_corridor(
    results: Sequence[CorridorTrialResult], config: CorridorBenchConfig, wall_time_s: float
) -> dict[str, Any]:
    """The JSON summary: per method the Table IV metrics on successful trials."""
    methods: dict[str, Any] = {}
    for m in config.methods:
        rs = [r for r in results if r.method == m]
        ok = [r for r in rs if r.success]
        methods[m] = {k: finite_stat([getattr(r, k) for r in ok]) for k in METRIC_KEYS}
        methods[m].update(
            success_pct=100.0 * len(ok) / max(len(rs), 1),
            trials=len(rs),
            outcomes={o: sum(r.outcome == o for r in rs) for o in sorted({r.outcome for r in rs})},
            events=finite_stat([r.events for r in ok]),
            max_pose_error_m=finite_stat([r.max_pose_error_m for r in ok]),
            duration_s=finite_stat([r.duration_s for r in ok]),
            errors=sum(r.outcome == "error" for r in rs),
        )
    paired = _paired(results, config)
    return {
        "suite": "corridor",
        "trials": config.trials,
        "wall_time_s": wall_time_s,
        "methods": methods,
        "paired": paired,
        "config": asdict(config),
    }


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


def write_corridor_run(
    directory: Path, results: Sequence[CorridorTrialResult], summary: dict[str, Any]
) -> Path:
    """Write summary.json, trials.json, table.md and figures into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "summary.json").write_text(json.dumps(summary, indent=2))
    (directory / "trials.json").write_text(json.dumps([asdict(r) for r in results], indent=1))
    (directory / "table.md").write_text(markdown_table(summary))
    from dfm2.eval.corridor.figures import plot_corridor_bench

    plot_corridor_bench(directory, results, summary)
    return directory
