"""Fly a committed reference path in the simulator and watch ν(t) for adversity.

Used to make the attribution dataset and as the nominal calibration flight. The
reference x_ref(t) moves along the waypoint polyline at a fixed speed (after a
short ramp) whatever the robot does — the plan the robot committed to — and the
robot tracks it with feed-forward velocity plus proportional position feedback.
So ν(t) = ‖x_obs(t) − x_ref(t)‖ measures what pushed the robot off its plan, not
re-planning.

Calibration (§III-A): :func:`calibration_flight` flies the same path in the same
world with every hazard removed — the nominal, anomaly-free space — and
calibrates θ on ν after the start-up transient. During a mission the detector
arms after the same ``warmup_s`` (the robot accelerating onto its plan lags it by
up to 0.3 m, which is the controller, not adversity); every frame goes into a
bounded ring buffer, so each event comes with the frames around it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import check_number_fields
from dfm2.monitor import (
    BreachDetector,
    BufferConfig,
    CalibrationConfig,
    DetectorConfig,
    FrameRingBuffer,
    calibrate,
)
from dfm2.monitor.buffer import Frame
from dfm2.monitor.calibration import Calibration
from dfm2.monitor.events import AdversityEvent
from dfm2.sim.core.truth import SceneTruth
from dfm2.sim.drone.scenario import Scenario
from dfm2.sim.drone.world import DroneWorld
from dfm2.types import VelocityCommand


@dataclass(frozen=True)
class PathFollowerConfig:
    """speed_mps: reference speed; ramp_s: time to reach it; position_gain: feedback
    gain on x_ref − x_obs [1/s]; max_correction_mps: cap of the feedback term.

    The robot's speed limit must exceed ``speed_mps`` (the generated warehouses
    allow 2.5 m/s): a robot pushed behind its plan can only catch up if it may fly
    faster than the plan moves, else an event never ends."""

    speed_mps: float = 1.5
    ramp_s: float = 4.0
    position_gain: float = 1.0
    max_correction_mps: float = 1.5

    def __post_init__(self) -> None:
        check_number_fields(self, ("speed_mps", "ramp_s"), strict=True)
        check_number_fields(self, ("position_gain", "max_correction_mps"))


class PathFollower:
    """Reference along a polyline of waypoints (W, 3) [m, world] and its tracker."""

    def __init__(self, waypoints_m: NDArray[np.float64], config: PathFollowerConfig | None = None):
        self.config = config or PathFollowerConfig()
        w = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
        if len(w) < 2:
            raise ValueError("waypoints_m: need at least two waypoints")
        seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
        keep = np.concatenate([[True], seg > 1e-9])
        self.waypoints_m = w[keep]
        self._cum = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(self.waypoints_m, axis=0), axis=1))]
        )

    @property
    def length_m(self) -> float:
        """Total path length [m]."""
        return float(self._cum[-1])

    def arc_length(self, t_s: float) -> float:
        """Distance along the path of the reference at time t_s (ramped speed)."""
        v, ramp = self.config.speed_mps, self.config.ramp_s
        s = 0.5 * v * t_s**2 / ramp if t_s < ramp else v * (t_s - 0.5 * ramp)
        return float(min(max(s, 0.0), self.length_m))

    def reference(self, t_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """x_ref (3,) and v_ref (3,) at time t_s."""
        s = self.arc_length(t_s)
        i = int(np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._cum) - 2))
        a, b = self.waypoints_m[i], self.waypoints_m[i + 1]
        direction = (b - a) / max(self._cum[i + 1] - self._cum[i], 1e-9)
        x = a + direction * (s - self._cum[i])
        speed = (
            0.0
            if s >= self.length_m
            else self.config.speed_mps * min(t_s / self.config.ramp_s, 1.0)
        )
        return x, direction * speed

    def command(self, t_s: float, x_obs: NDArray[np.float64]) -> VelocityCommand:
        """Feed-forward plus capped proportional feedback towards x_ref(t_s)."""
        x_ref, v_ref = self.reference(t_s)
        corr = self.config.position_gain * (x_ref - x_obs)
        n = float(np.linalg.norm(corr))
        if n > self.config.max_correction_mps:
            corr *= self.config.max_correction_mps / n
        v = v_ref + corr
        return VelocityCommand(float(v[0]), float(v[1]), float(v[2]), 0.0)


@dataclass
class FlightRecord:
    """What one flight produced: signal, events (with their frames), calibration."""

    t_s: NDArray[np.float64]
    x_obs: NDArray[np.float64]
    x_ref: NDArray[np.float64]
    nu: NDArray[np.float64]
    calibration: Calibration
    events: list[AdversityEvent] = field(default_factory=list)
    event_frames: list[list[Frame]] = field(default_factory=list)
    outcome: str = "running"
    label_names: dict[int, str] = field(default_factory=dict)
    event_truth: list[SceneTruth] = field(default_factory=list)


def mission_waypoints(scenario: Scenario) -> NDArray[np.float64]:
    """Start, entry of the aisle that holds the goal (on its centre line), goal."""
    start = np.asarray(scenario.robot.start_m, dtype=float)
    goal = np.asarray(scenario.robot.goal_m, dtype=float)
    if not scenario.world.aisles:
        return np.stack([start, goal])
    aisle = min(scenario.world.aisles, key=lambda a: abs(a.start_m[1] - goal[1]))
    entry = np.array([aisle.start_m[0], aisle.start_m[1], goal[2]])
    return np.stack([start, entry, goal])


def calibration_flight(
    world: DroneWorld,
    scenario: Scenario,
    seed: int,
    waypoints_m: NDArray[np.float64] | None = None,
    *,
    duration_s: float = 10.0,
    warmup_s: float = 4.0,
    follower: PathFollowerConfig | None = None,
    config: CalibrationConfig | None = None,
) -> Calibration:
    """θ from flying the mission path for ``duration_s`` with the hazards removed."""
    nominal = replace(scenario, hazards=())
    path = PathFollower(
        mission_waypoints(scenario) if waypoints_m is None else waypoints_m, follower
    )
    obs = world.reset(nominal, seed=seed)
    nus = []
    while not obs.done and obs.t_s < duration_s:
        x_ref, _ = path.reference(obs.t_s)
        if obs.t_s >= warmup_s:
            nus.append(float(np.linalg.norm(obs.state.position_m - x_ref)))
        obs = world.step(path.command(obs.t_s, obs.state.position_m))
    return calibrate(np.array(nus), config or CalibrationConfig())


def fly_path(
    world: DroneWorld,
    scenario: Scenario,
    seed: int,
    waypoints_m: NDArray[np.float64] | None = None,
    *,
    calibration: Calibration | None = None,
    warmup_s: float = 4.0,
    follower: PathFollowerConfig | None = None,
    buffer_config: BufferConfig | None = None,
    pre_onset_s: float = 1.0,
    post_offset_s: float = 0.5,
) -> FlightRecord:
    """Fly ``waypoints_m`` (default: the mission path) until the episode ends, with θ
    from ``calibration`` (default: a :func:`calibration_flight` first)."""
    if calibration is None:
        calibration = calibration_flight(world, scenario, seed, waypoints_m, follower=follower)
    path = PathFollower(
        mission_waypoints(scenario) if waypoints_m is None else waypoints_m, follower
    )
    obs = world.reset(scenario, seed=seed)
    buffer = FrameRingBuffer(buffer_config or BufferConfig(max_frames=120))
    ts, xs, refs = [], [], []
    detector = BreachDetector(DetectorConfig(threshold=calibration))
    events: list[AdversityEvent] = []
    frames: list[list[Frame]] = []
    truth: list[SceneTruth] = []  # per event: the label images of its frames
    while True:
        t = obs.t_s
        x_ref, _ = path.reference(t)
        ts.append(t), xs.append(obs.state.position_m), refs.append(x_ref)
        if obs.frame is not None:
            buffer.push(obs.frame)
        nu = float(np.linalg.norm(obs.state.position_m - x_ref))
        if t >= warmup_s:
            for ev in detector.update(t, nu, obs.state.position_m, x_ref):
                events.append(ev)
                frames.append(buffer.frames_for_event(ev, pre_onset_s, post_offset_s))
                truth.append(world.scene_truth.snapshot([f.t_s for f in frames[-1]]))
        finished = t > path.length_m / path.config.speed_mps + path.config.ramp_s + 2.0
        if obs.done or finished:
            break
        obs = world.step(path.command(t, obs.state.position_m))
    for ev in detector.flush():
        events.append(ev)
        frames.append(buffer.frames_for_event(ev, pre_onset_s, post_offset_s))
        truth.append(world.scene_truth.snapshot([f.t_s for f in frames[-1]]))
    x_obs, x_ref = np.array(xs), np.array(refs)
    return FlightRecord(
        t_s=np.array(ts),
        x_obs=x_obs,
        x_ref=x_ref,
        nu=np.linalg.norm(x_obs - x_ref, axis=1),
        calibration=calibration,
        events=events,
        event_frames=frames,
        outcome=obs.outcome,
        label_names=dict(world.label_names),
        event_truth=truth,
    )
