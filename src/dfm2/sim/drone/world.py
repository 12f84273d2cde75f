"""The embedded drone world: a scenario built in pybullet, a PyFlyt quadrotor in its
hazards' wind, a camera, crash detection and a ground-truth log.

Interface for agents (nothing PyFlyt-specific leaks out)::

    world = DroneWorld()
    obs = world.reset(scenario, seed=1)          # -> dfm2.types.Observation
    while not obs.done:
        obs = world.step(VelocityCommand(...))   # world-frame velocity + yaw rate

Episode ends: ``goal`` (within goal tolerance), ``crash`` (the collision envelope,
a sphere of ``RobotSpec.radius_m``, touches a rack, object, hazard body or wall, or
the body touches the floor after take-off), ``out_of_bounds``, ``timeout`` (the
scenario's time limit, or — with ``stall_limit_s`` set — that long without getting
``STALL_PROGRESS_M`` closer to the goal than ever before: the robot is stuck).
Determinism: the same scenario and seed (≥ 1; PyFlyt treats 0 as "no seed") give
an identical trajectory, in this process or another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import check_number_fields
from dfm2.sim.core.camera import camera_pose
from dfm2.sim.core.cameras import make_camera
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.pybullet_client import (
    bind_client_calls,
    quiet_native_output,
    render_client,
)
from dfm2.sim.core.truth import SceneTruth
from dfm2.sim.core.world import EpisodeWorld, check_seed
from dfm2.sim.core.world_builder import build_world
from dfm2.sim.drone.bodies import scenario_box_groups
from dfm2.sim.drone.episode import EpisodeLog, EpisodeResult
from dfm2.sim.drone.scenario import Scenario
from dfm2.sim.drone.vehicle import (
    MODEL_NAME,
    AltitudeHold,
    QuadrotorConfig,
    model_dir,
)
from dfm2.sim.drone.wind import HazardWindField
from dfm2.types import Frame, Observation, RobotState, VelocityCommand

_ALTITUDE_HOLD_MODE = 8  # PyFlyt custom controller id (must be > 7), on base mode 6
# The pybullet calls (and constant) PyFlyt's Aviary makes on every physics step or
# more often. Bound once per reset they skip BulletClient.__getattr__, which builds
# a new functools.partial for each of ~150 k calls per 20 s flight: ≈ 10 % of a
# camera-off flight's CPU time, physics unchanged (see bind_client_calls).
_HOT_PYBULLET_CALLS = (
    "LINK_FRAME",
    "applyExternalForce",
    "applyExternalTorque",
    "getContactPoints",
    "getBasePositionAndOrientation",
    "getBaseVelocity",
    "getMatrixFromQuaternion",
    "getEulerFromQuaternion",
    "getLinkStates",
    "stepSimulation",
)
STALL_PROGRESS_M = 0.5
"""Progress toward the goal [m] that resets a scenario's ``stall_limit_s`` clock."""


@dataclass(frozen=True)
class DroneWorldConfig:
    """Simulation settings.

    step_hz: rate of ``step`` calls (agent decisions); must divide the control rate.
    settle_s: hover time before t = 0 so that every episode starts steady.
    floor_contact_m: the body counts as touching the floor below this height.
    takeoff_height_m: floor contact only counts once the drone has been this high.
    fast_render: with the ``tinyrenderer`` camera backend (``CameraSpec.backend``),
        render each frame with only the boxes that can show in it
        (:class:`dfm2.sim.core.camera.ViewCuller`) and the floor drawn in closed form
        (:class:`dfm2.sim.core.camera.FloorPlane`); False lets pybullet render every box
        and the floor plane (the same image, slower; see docs/simulator.md).
    """

    step_hz: float = 20.0
    settle_s: float = 1.0
    floor_contact_m: float = 0.05
    takeoff_height_m: float = 0.3
    fast_render: bool = True
    quadrotor: QuadrotorConfig = field(default_factory=QuadrotorConfig)

    def __post_init__(self) -> None:
        check_number_fields(self, ("step_hz",), strict=True)
        check_number_fields(self, ("settle_s", "floor_contact_m", "takeoff_height_m"))


class DroneWorld(EpisodeWorld):
    """PyFlyt/pybullet world for one scenario at a time (see module docstring)."""

    def __init__(self, config: DroneWorldConfig | None = None) -> None:
        self.config = config or DroneWorldConfig()
        ctrl_hz = self.config.quadrotor.control_hz
        ratio = ctrl_hz / self.config.step_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"step_hz: {self.config.step_hz} must divide the control rate {ctrl_hz} Hz"
            )
        self._substeps = round(ratio)
        self._env = None
        self._scene = None  # render-only pybullet client holding the static boxes
        self.scenario: Scenario | None = None
        self.scene_truth = SceneTruth()  # per-frame instance ids, for sim perception and scoring

    # ------------------------------------------------------------------ episode
    def reset(self, scenario: Scenario, seed: int) -> Observation:
        """Build ``scenario`` and return the first observation (t = 0, with a frame)."""
        seed = check_seed(seed)
        self.close()
        cfg = self.config
        robot = scenario.robot
        with quiet_native_output():
            from PyFlyt.core import Aviary

            env = Aviary(
                start_pos=np.array([robot.start_m], dtype=float),
                start_orn=np.array([[0.0, 0.0, robot.start_yaw_rad]]),
                drone_type="quadx",
                drone_options=dict(
                    model_dir=model_dir(cfg.quadrotor),
                    drone_model=MODEL_NAME,
                    control_hz=cfg.quadrotor.control_hz,
                ),
                seed=int(seed),
            )
            bind_client_calls(env, _HOT_PYBULLET_CALLS)
            self._scene = scene = render_client()  # the airframe sits behind its camera
            built = build_world(scene, scenario_box_groups(scenario))
        self._env = env
        self.scenario = scenario
        self.label_names: dict[int, str] = built.label_names
        self._built = built
        self.scene_truth.reset(built.label_names, built.obstacles)
        self.obstacles: BoxSet = built.obstacles
        self._obstacle_labels = built.obstacle_labels
        self.wind = HazardWindField(
            scenario.hazards, rng=np.random.default_rng(seed), obstacles=built.obstacles
        )
        env.register_wind_field_function(self.wind)
        self._camera = make_camera(scenario.camera.backend, scene, built, fast=cfg.fast_render)

        period = 1.0 / cfg.quadrotor.control_hz
        env.drones[0].register_controller(
            _ALTITUDE_HOLD_MODE, lambda: AltitudeHold(period, cfg.quadrotor), base_mode=6
        )
        env.set_mode(_ALTITUDE_HOLD_MODE)
        env.set_setpoint(0, np.zeros(4))
        for _ in range(round(cfg.settle_s * cfg.quadrotor.control_hz)):
            env.step()
        self._t0 = env.elapsed_time
        self._steps = 0
        self._next_frame_t = 0.0
        self._max_height = float(env.state(0)[3, 2])
        self._outcome = "running"
        self._closest_m, self._progress_t = math.inf, 0.0
        self.log = EpisodeLog()
        self.result: EpisodeResult | None = None
        return self._observe(VelocityCommand(), crash_label=None)

    def step(self, command: VelocityCommand) -> Observation:
        """Apply a world-frame velocity command for 1/step_hz seconds."""
        cmd = self._checked_command(command)
        # PyFlyt mode-6 order is (vx, vy, yaw_rate, vz).
        self._env.set_setpoint(
            0, np.array([cmd.vx_mps, cmd.vy_mps, cmd.yaw_rate_radps, cmd.vz_mps])
        )
        crash_label = None
        # Only boxes within a metre can be reached during one step (≤ 0.2 m at the
        # speed limit plus wind), so the per-substep crash check looks at those.
        pos = self._env.state(0)[3]
        reach = self.scenario.robot.radius_m + 1.0
        near = np.flatnonzero(self.obstacles.signed_distance(pos[None, :])[0] < reach)
        nearby = self.obstacles.subset(near)
        for _ in range(self._substeps):
            self._env.step()
            crash_label = self._check_crash(nearby, near)
            if crash_label is not None:
                break
        self._steps += 1
        return self._observe(cmd, crash_label)

    def close(self) -> None:
        """Disconnect the pybullet clients (also done by the next reset)."""
        with quiet_native_output():
            for client in (self._env, self._scene):
                if client is not None:
                    client.disconnect()
        self._env = self._scene = None

    def _ready(self) -> bool:
        return self._env is not None and self.scenario is not None

    # ------------------------------------------------------------------ helpers
    @property
    def t_s(self) -> float:
        """Episode time [s]."""
        assert self._env is not None
        return float(self._env.elapsed_time - self._t0)

    def state(self) -> RobotState:
        """Current ground-truth robot state."""
        assert self._env is not None
        s = self._env.state(0)  # [ang_vel (body), ang_pos (rpy), lin_vel (body), lin_pos]
        roll, pitch, yaw = s[1]
        R = _rotation_rpy(roll, pitch, yaw)
        return RobotState(
            position_m=s[3].copy(),
            velocity_mps=R @ s[2],
            attitude_rpy_rad=s[1].copy(),
            angular_velocity_radps=s[0].copy(),
        )

    def _check_crash(self, boxes: BoxSet, box_index: NDArray[np.int64]) -> str | None:
        """Label of what the envelope touches among ``boxes`` (indices ``box_index``
        into the obstacles), "floor", or None."""
        assert self._env is not None and self.scenario is not None
        pos = self._env.state(0)[3]
        self._max_height = max(self._max_height, float(pos[2]))
        dist, idx = boxes.nearest(pos[None, :])
        if dist[0] < self.scenario.robot.radius_m:
            return self._obstacle_labels[int(box_index[idx[0]])]
        if pos[2] < self.config.floor_contact_m and self._max_height > self.config.takeoff_height_m:
            return "floor"
        return None

    def _observe(self, cmd: VelocityCommand, crash_label: str | None) -> Observation:
        assert self.scenario is not None
        scenario, t = self.scenario, self.t_s
        state = self.state()
        pos = state.position_m
        size = np.asarray(scenario.world.size_m)
        if crash_label is not None:
            self._outcome = "crash"
        elif np.any(pos < 0.0) or np.any(pos > size):
            self._outcome = "out_of_bounds"
        elif (goal_m := float(np.linalg.norm(pos - np.asarray(scenario.robot.goal_m)))) <= (
            scenario.robot.goal_tolerance_m
        ):
            self._outcome = "goal"
        elif t >= scenario.time_limit_s or self._stalled(t, goal_m):
            self._outcome = "timeout"
        frame = None
        if t + 1e-9 >= self._next_frame_t:
            frame = self._capture(t, state)
            self._next_frame_t += 1.0 / scenario.camera.rate_hz
        wind = self.wind(t + self._t0, pos[None, :])[0]
        clearance = float(self.obstacles.nearest(pos[None, :])[0][0])
        contact = bool(self._env.contact_array[self._env.drones[0].Id].any())
        self.log.append(t, state, cmd.as_array(), wind, clearance, contact)
        done = self._outcome != "running"
        if done:
            self.result = EpisodeResult.from_log(self.log, self._outcome, crash_label, scenario)
        info = {"wind_mps": wind, "clearance_m": clearance, "crash_label": crash_label}
        return self._observation(t, state, frame, info=info)

    def _stalled(self, t: float, goal_distance_m: float) -> bool:
        """No new ``STALL_PROGRESS_M`` toward the goal for the scenario's stall limit."""
        assert self.scenario is not None
        d = goal_distance_m
        if d <= self._closest_m - STALL_PROGRESS_M:
            self._closest_m, self._progress_t = d, t
        limit = self.scenario.stall_limit_s
        return limit is not None and t - self._progress_t >= limit

    def _capture(self, t: float, state: RobotState) -> Frame:
        assert self._env is not None and self.scenario is not None
        spec = self.scenario.camera
        img = self._camera.capture(spec, camera_pose(state.position_m, state.yaw_rad, spec))
        self.scene_truth.record(t, img.labels, img.T_world_cam)
        return Frame(t, img.rgb, img.depth_m, img.K, img.T_world_cam)


def _rotation_rpy(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    """Body-to-world rotation for pybullet's (roll, pitch, yaw) Euler angles."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
