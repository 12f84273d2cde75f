"""One corridor mission of a ground-robot agent: calibration run, then the mission.

As for the drone (§III-A): the agent first drives its plan for ``calibration_s`` in
the same corridor made nominal (:func:`~dfm2.sim.ground.corridor_gen.nominal_corridor`:
every sheet as textured as the walls, every torch off — same objects, same instance
ids), recording ν = Tr(Σ) to calibrate θ; then the world is reset to the real
corridor and the mission runs to its end.

Metrics of the mission (docs/corridor.md): mean VO inlier ratio over the frames,
mean Tr(Σ) over the steps, degradation time = time with Tr(Σ) > θ [s], where θ is
:func:`dfm2.monitor.calibrate` of the calibration run's ν after the warm-up — the
same rule and samples as the agent's own θ, computed here so that a method without
a slow loop is measured with the same threshold.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.agent.base import Agent, MissionSpec
from dfm2.eval.common.mission import run_calibration
from dfm2.monitor import calibrate
from dfm2.sim.ground.corridor import CorridorScenario
from dfm2.sim.ground.corridor_gen import nominal_corridor
from dfm2.sim.ground.log import GroundEpisodeResult
from dfm2.sim.ground.world import GroundWorld, corridor_mission_waypoints
from dfm2.types import Observation


@dataclass(frozen=True)
class CorridorRun:
    """What :func:`drive_corridor` measured.

    result: the world's episode result; theta: θ of the calibration run (NaN if it
    could not be calibrated); inlier_ratio, cov_trace, degradation_time_s: the
    mission metrics (module docstring); log: the world's per-step arrays.
    """

    result: GroundEpisodeResult
    theta: float
    inlier_ratio: float
    cov_trace: float
    degradation_time_s: float
    log: dict[str, NDArray[np.float64]]


def corridor_mission(scenario: CorridorScenario, calibration_s: float) -> MissionSpec:
    """The agent's mission: centre-line reference, goal, robot size and speed."""
    r = scenario.robot
    return MissionSpec(
        reference_waypoints_m=corridor_mission_waypoints(scenario),
        goal_m=np.array([r.goal_xy_m[0], r.goal_xy_m[1], 0.0]),
        goal_tolerance_m=r.goal_tolerance_m,
        robot_radius_m=r.width_m / 2.0,
        max_speed_mps=r.max_speed_mps,
        calibration_s=float(calibration_s),
    )


def mission_metrics(
    log: dict[str, NDArray[np.float64]], theta: float, dt_s: float
) -> tuple[float, float, float]:
    """(mean inlier ratio, mean Tr(Σ), time with Tr(Σ) > θ [s]) of a mission log."""
    ratio = log["inlier_ratio"][np.isfinite(log["inlier_ratio"])]
    tr = log["cov_trace"]
    deg = float(dt_s * np.count_nonzero(tr > theta)) if np.isfinite(theta) else float("nan")
    return (
        float(ratio.mean()) if ratio.size else float("nan"),
        float(tr.mean()) if tr.size else float("nan"),
        deg,
    )


def drive_corridor(
    world: GroundWorld,
    agent: Agent,
    scenario: CorridorScenario,
    seed: int,
    calibration_s: float = 10.0,
    warmup_s: float | None = None,
) -> CorridorRun:
    """Calibrate, then drive the mission (module docstring)."""
    mission = corridor_mission(scenario, calibration_s)
    warm = warmup_s if warmup_s is not None else _warmup(agent)
    cal: list[float] = []

    def record(obs: Observation) -> None:
        if obs.t_s >= warm:
            cal.append(float(obs.info["cov_trace"]))

    run_calibration(world, agent, nominal_corridor(scenario), seed, mission, record)
    try:
        theta = calibrate(np.asarray(cal)).threshold
    except ValueError:
        theta = float("nan")
    obs = world.reset(scenario, seed=seed)
    agent.start_mission(obs)
    while not obs.done:
        obs = world.step(agent.act(obs))
    assert world.result is not None
    log = world.log.arrays()
    inl, tr, deg = mission_metrics(log, theta, 1.0 / world.config.step_hz)
    return CorridorRun(world.result, float(theta), inl, tr, deg, log)


def _warmup(agent: Any) -> float:
    """The agent's calibration warm-up [s]: its config's ``monitor`` setting, or 2 s for
    an agent that is not a dfm2 :class:`~dfm2.agent.ExperienceAgent`."""
    monitor = getattr(getattr(agent, "config", None), "monitor", None)
    return float(monitor.calibration_warmup_s) if monitor is not None else 2.0
