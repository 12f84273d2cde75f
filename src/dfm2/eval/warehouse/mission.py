"""One mission in the embedded simulator: calibration flight, then the mission (§III-A).

Used by ``dfm2 demo`` and ``dfm2 bench`` so both fly exactly the same protocol:

1. the world is reset to a *nominal* copy of the scenario — every hazard switched
   off (same objects, same instance ids, no wind) — and the agent flies its
   calibration flight there until it has calibrated θ;
2. the world is reset to the real scenario and the agent flies the mission; every
   step's time, position and ν (distance from the committed plan) is recorded.

The calibration flight does not depend on the method (no hazard term is planned
with then), so a benchmark flies it once per trial (:func:`calibrate_nominal`) and
hands θ to every method.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2.agent.base import Agent, MissionSpec
from dfm2.eval.common.mission import run_calibration
from dfm2.eval.warehouse.flight import mission_waypoints
from dfm2.monitor import Calibration
from dfm2.sim.drone.episode import EpisodeResult
from dfm2.sim.drone.scenario import Scenario
from dfm2.sim.drone.world import DroneWorld
from dfm2.sim.perception import bind_simulated_perception
from dfm2.types import Observation


def nominal_copy(scenario: Scenario) -> Scenario:
    """The scenario with every hazard switched off: the anomaly-free space of §III-A."""
    return replace(scenario, hazards=tuple(replace(h, strength_mps=0.0) for h in scenario.hazards))


def mission_spec(scenario: Scenario, calibration_s: float) -> MissionSpec:
    """What the agent is told: the scenario's reference path, goal, radius, speed limit."""
    return MissionSpec(
        reference_waypoints_m=mission_waypoints(scenario),
        goal_m=np.asarray(scenario.robot.goal_m, dtype=float),
        goal_tolerance_m=scenario.robot.goal_tolerance_m,
        robot_radius_m=scenario.robot.radius_m,
        max_speed_mps=scenario.robot.max_speed_mps,
        calibration_s=calibration_s,
    )


@dataclass(frozen=True)
class MissionRecord:
    """One flown mission: t_s (N,) sim time [s]; position_m (N, 3) world ENU; nu_m (N,)
    distance from the committed plan [m] (0 before a plan exists); sample 0 is the
    mission's start; result: the episode's outcome record; theta_m: the agent's
    calibrated threshold θ [m] (0 when it has none)."""

    t_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    nu_m: NDArray[np.float64]
    result: EpisodeResult
    theta_m: float = 0.0

    def _integral(self, values: NDArray[np.float64]) -> float:
        dt = np.diff(self.t_s, prepend=self.t_s[0] if self.t_s.size else 0.0)
        return float(np.dot(values, dt))

    @property
    def cum_disturbance_m(self) -> float:
        """∫ (ν − θ)⁺ dt over the mission [m·s, reported in m as in Table III]: how far
        the world pushed the robot beyond the calibrated noise floor (docs/bench.md)."""
        return self._integral(np.maximum(self.nu_m - self.theta_m, 0.0))

    @property
    def cum_tracking_error_m(self) -> float:
        """∫ ν dt over the mission [m·s]: the raw tracking error, noise floor included."""
        return self._integral(self.nu_m)

    def peak_nu_near(self, point_xy_m: ArrayLike, radius_m: float = 3.0) -> float:
        """Largest ν while the robot was within ``radius_m`` (horizontally) of
        ``point_xy_m`` (0 if it never was)."""
        d = np.linalg.norm(self.position_m[:, :2] - np.asarray(point_xy_m, float)[:2], axis=1)
        near = d < radius_m
        return float(self.nu_m[near].max()) if near.any() else 0.0

    def nearest_approach_index(self, point_xy_m: ArrayLike) -> int:
        """Index of the sample closest (horizontally) to ``point_xy_m``."""
        d = np.linalg.norm(self.position_m[:, :2] - np.asarray(point_xy_m, float)[:2], axis=1)
        return int(np.argmin(d))


def calibrate_nominal(
    world: DroneWorld,
    scenario: Scenario,
    seed: int,
    calibration_s: float = 10.0,
    agent_overrides: Mapping[str, Any] | None = None,
) -> Calibration | None:
    """θ from one calibration flight in the nominal copy, flown by the geometry-only
    agent (every method's calibration flight is this flight: the planner has no
    hazard term then) with ``agent_overrides`` (e.g. the run's cruise speed); None
    when there were too few samples."""
    from dfm2.agent.methods import make_agent

    agent = make_agent("droan-gl", **dict(agent_overrides or {}))
    spec = mission_spec(scenario, calibration_s)
    obs = run_calibration(world, agent, nominal_copy(scenario), seed, spec)
    agent.start_mission(obs)  # closes the calibration
    return agent.calibration  # type: ignore[attr-defined]


def fly_mission(
    world: DroneWorld,
    agent: Agent,
    scenario: Scenario,
    seed: int,
    calibration_s: float = 10.0,
    calibration: Calibration | None = None,
    on_step: Callable[[Observation, Agent], None] | None = None,
) -> MissionRecord:
    """Calibrate the agent in the nominal copy (unless ``calibration`` is given: then
    it starts calibrated), then fly the mission; see module doc. ``on_step(obs,
    agent)`` sees every mission observation, right after the agent acted on it (so
    ``agent.planned_position_m`` is that step's setpoint), and the final one."""
    spec = replace(mission_spec(scenario, calibration_s), calibration=calibration)
    if calibration is None:
        run_calibration(world, agent, nominal_copy(scenario), seed, spec)
    obs = world.reset(scenario, seed=seed)
    if calibration is not None:
        bind_simulated_perception(agent, world)
        agent.reset(spec)
    agent.start_mission(obs)
    ts, xs, nus = [obs.t_s], [obs.state.position_m], [0.0]
    while not obs.done:
        command = agent.act(obs)
        if on_step is not None:
            on_step(obs, agent)
        obs = world.step(command)
        nu = agent.tracking_error_m
        ts.append(obs.t_s)
        xs.append(obs.state.position_m)
        nus.append(0.0 if nu is None else float(nu))
    if on_step is not None:
        on_step(obs, agent)
    result = world.result
    if result is None:  # pragma: no cover - the loop only ends on done
        raise RuntimeError("fly_mission: the episode ended without a result")
    cal = getattr(agent, "calibration", None)
    return MissionRecord(
        t_s=np.asarray(ts, dtype=float),
        position_m=np.asarray(xs, dtype=float).reshape(-1, 3),
        nu_m=np.asarray(nus, dtype=float),
        result=result,
        theta_m=0.0 if cal is None else float(cal.threshold),
    )


class MissionOutputs:
    """The opt-in recordings of one flown mission: a ROS 2 bag (``--record``,
    :class:`~dfm2.eval.rosbag.MissionRecorder`, with the world's ``truth``) and a rerun
    ``.rrd`` file (``--rerun``, :class:`~dfm2.eval.common.rerun_log.RerunRecording`).
    Both paths are checked before either is opened, so a refused one leaves nothing
    behind; use as a context manager around the flight."""

    def __init__(self, bag: Path | None, rrd: Path | None, truth: Any = None) -> None:
        from dfm2.eval.common.rerun_log import RerunRecording, check_new_recording

        if rrd is not None:
            check_new_recording(rrd)
        self.recorder: Any = None
        self.rerun: RerunRecording | None = None
        if bag is not None:
            from dfm2.eval.rosbag import MissionRecorder

            self.recorder = MissionRecorder(bag)  # refuses an existing path
        try:
            self.rerun = None if rrd is None else RerunRecording(rrd)
        except BaseException:
            self.close()
            raise
        self._hooks: list[Callable[[Observation, Agent], None]] = []
        if self.recorder is not None:
            self._hooks.append(self.recorder.step_hook(truth))
        if self.rerun is not None:
            self._hooks.append(self.rerun.on_step)

    @property
    def on_step(self) -> Callable[[Observation, Agent], None] | None:
        """The mission's ``on_step(obs, agent)`` feeding every recording (None: none)."""
        return self._step if self._hooks else None

    def _step(self, obs: Observation, agent: Agent) -> None:
        for hook in self._hooks:
            hook(obs, agent)

    def finish(self, summary: dict[str, Any]) -> None:
        """After the flight: what the rerun recording logs at the end (the events of
        the agent ``summary``, the learned fields)."""
        if self.rerun is not None:
            self.rerun.finish(summary)

    def close(self) -> None:
        """Close every recording (what was written stays readable); idempotent."""
        for recording in (self.recorder, self.rerun):
            if recording is not None:
                recording.close()

    def __enter__(self) -> MissionOutputs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
