"""The corridor world for the wheeled robot: kinematics, camera, range sensor and the
perception-degradation model, behind the same interface as :class:`DroneWorld`::

    world = GroundWorld()
    obs = world.reset(corridor_scenario, seed=1)   # -> dfm2.types.Observation
    while not obs.done:
        obs = world.step(VelocityCommand(vx_mps=..., vy_mps=..., yaw_rate_radps=...))

What the robot reports is what its estimator believes (:mod:`dfm2.sim.ground.vo_model`):
``obs.state`` is the *estimated* pose (position (x̂, ŷ, 0), yaw ŷaw, odometry speeds)
with ``pose_covariance`` Σ (3×3 over x, y, yaw), and each camera frame carries the
camera pose computed from the estimate (the robot maps where it thinks it is). The
images and the range scan are rendered from the true pose; the scan is in the
robot frame. Ground truth is in ``obs.info`` and :attr:`GroundWorld.log`.

Commands: a world-frame velocity whose projection on the robot's *estimated*
heading is the forward speed v (a unicycle cannot move sideways), and the yaw rate
ω; limits and accelerations in :class:`~dfm2.sim.ground.corridor.GroundRobotSpec`.

Episode ends: ``crash`` (the robot disc touches a box), ``goal`` (the estimate is
within ``goal_tolerance_m`` of the goal and the truth within ``max_goal_error_m``),
``lost`` (the estimate is there, the truth is not: the robot stops at the wrong
place), ``timeout``. Rendering: pybullet DIRECT with the drone's box builder and
camera (:mod:`dfm2.sim.core.world_builder`, :mod:`dfm2.sim.core.camera`). Same scenario and
seed → identical episode.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field

import numpy as np

from dfm2.sim.core.camera import camera_pose
from dfm2.sim.core.cameras import make_camera
from dfm2.sim.core.pybullet_client import quiet_native_output, render_client
from dfm2.sim.core.truth import SceneTruth
from dfm2.sim.core.world import EpisodeWorld, check_seed
from dfm2.sim.core.world_builder import LabelledBox, build_world, labelled_box
from dfm2.sim.ground.corridor import (
    CEILING_LABEL,
    CorridorScenario,
    ceiling_box,
    corridor_geometry,
    wall_boxes,
)
from dfm2.sim.ground.log import GroundEpisodeLog, GroundEpisodeResult
from dfm2.sim.ground.robot import (
    UnicycleState,
    beam_angles,
    footprint_clearance,
    laser_scan,
    unicycle_step,
)
from dfm2.sim.ground.vo_model import (
    PoseEstimator,
    TorchSource,
    VOMeasurement,
    VOModelConfig,
    measure,
    torch_saturation,
    view_texture,
)
from dfm2.types import Frame, LaserScan, Observation, RobotState, VelocityCommand


@dataclass(frozen=True)
class GroundWorldConfig:
    """step_hz: rate of ``step`` calls; vo: the degradation model's parameters."""

    step_hz: float = 10.0
    vo: VOModelConfig = field(default_factory=VOModelConfig)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.step_hz) and 0.0 < self.step_hz <= 100.0):
            raise ValueError(f"step_hz: must be in (0, 100], got {self.step_hz!r}")


def corridor_box_groups(scenario: CorridorScenario) -> list[list[LabelledBox]]:
    """The corridor's boxes for :func:`build_world`: the walls, then surfaces / torch
    bodies / objects and the ceiling, in that order, so instance id i + 2 is box i of
    :func:`corridor_geometry` and the ceiling last."""
    geo = corridor_geometry(scenario)
    B = geo.boxes
    boxes = [
        labelled_box(geo.labels[i], B.centers_m[i], B.sizes_m[i], B.yaws_rad[i])
        for i in range(len(B))
    ]
    n_walls = len(wall_boxes(scenario.corridor))
    rest = boxes[n_walls:]
    if scenario.corridor.ceiling:
        rest.append(labelled_box(CEILING_LABEL, *ceiling_box(scenario.corridor)))
    return [boxes[:n_walls], rest]


class GroundWorld(EpisodeWorld):
    """pybullet-rendered corridor world for one scenario at a time (module docstring)."""

    def __init__(self, config: GroundWorldConfig | None = None) -> None:
        self.config = config or GroundWorldConfig()
        if not isinstance(self.config, GroundWorldConfig):
            raise ValueError(f"config: expected GroundWorldConfig, got {type(config).__name__}")
        self._client = None
        self.scenario: CorridorScenario | None = None
        self.scene_truth = SceneTruth()  # per-frame instance ids, for sim perception and scoring

    # ------------------------------------------------------------------ episode
    def reset(self, scenario: CorridorScenario, seed: int) -> Observation:
        """Build ``scenario`` and return the first observation (t = 0, with a frame)."""
        seed = check_seed(seed)
        if not isinstance(scenario, CorridorScenario):
            raise ValueError(f"scenario: expected CorridorScenario, got {type(scenario).__name__}")
        self.close()
        with quiet_native_output():
            client = render_client()
        built = build_world(client, corridor_box_groups(scenario))
        self._client, self._built, self.scenario = client, built, scenario
        self.label_names: dict[int, str] = dict(built.label_names)
        self.scene_truth.reset(built.label_names, built.obstacles)
        self.geometry = geo = corridor_geometry(scenario)
        self._recolour(scenario)
        self._camera = make_camera(scenario.camera.backend, client, built, fast=False)
        n_ids = max(self.label_names) + 1
        vo = self.config.vo
        self.texture_by_id = np.zeros(n_ids)
        self.texture_by_id[1] = vo.floor_texture
        self.texture_by_id[2 : 2 + len(geo.labels)] = geo.texture
        if scenario.corridor.ceiling:
            self.texture_by_id[2 + len(geo.labels)] = vo.ceiling_texture
        self.ambiguous_by_id = np.zeros(n_ids, dtype=bool)
        for i, kind in enumerate(geo.kinds):
            self.ambiguous_by_id[i + 2] = kind == "surface" and geo.texture[i] < 0.5
        self.torches = [
            TorchSource(
                np.asarray(t.position_m, dtype=float),
                np.array([np.cos(t.yaw_rad), np.sin(t.yaw_rad), 0.0]),
                float(np.radians(t.beam_half_angle_deg)),
                float(t.range_m),
                float(t.intensity),
            )
            for t in scenario.torches
        ]
        seq = np.random.SeedSequence(int(seed))
        est_rng, vo_rng = (np.random.default_rng(s) for s in seq.spawn(2))
        self._vo_rng = vo_rng
        r = scenario.robot
        self._truth = UnicycleState(*r.start_xy_m, r.start_yaw_rad)
        self.estimator = PoseEstimator(self._truth.pose, vo, est_rng)
        self._dt = 1.0 / self.config.step_hz
        self._steps = 0
        self._next_frame_t = 0.0
        self._outcome = "running"
        self._crash_label: str | None = None
        self.last_vo: VOMeasurement | None = None
        self.log = GroundEpisodeLog()
        self.result: GroundEpisodeResult | None = None
        return self._observe(np.zeros(2))

    def step(self, command: VelocityCommand) -> Observation:
        """Apply a velocity command for 1/step_hz seconds (see module docstring)."""
        cmd = self._checked_command(command)
        yaw_hat = float(self.estimator.mean[2])
        v_cmd = cmd.vx_mps * np.cos(yaw_hat) + cmd.vy_mps * np.sin(yaw_hat)
        self._truth = unicycle_step(
            self._truth, v_cmd, cmd.yaw_rate_radps, self._dt, self.scenario.robot
        )
        self.estimator.predict(self._truth.v_mps, self._truth.w_radps, self._dt)
        self._steps += 1
        return self._observe(np.array([v_cmd, cmd.yaw_rate_radps]))

    def close(self) -> None:
        """Disconnect the pybullet client (also done by the next reset)."""
        if self._client is not None:
            with contextlib.suppress(Exception):
                self._client.disconnect()
            self._client = None

    def _ready(self) -> bool:
        return self._client is not None and self.scenario is not None

    # ------------------------------------------------------------------ helpers
    @property
    def t_s(self) -> float:
        """Episode time [s]."""
        return self._steps * self._dt

    @property
    def true_pose(self) -> np.ndarray:
        """(3,) ground-truth (x, y, yaw)."""
        return self._truth.pose

    def _recolour(self, scenario: CorridorScenario) -> None:
        """Give each surface its own colour (build_world colours by label)."""
        b = self._built
        for i, s in enumerate(scenario.surfaces):
            inst = 2 + len(wall_boxes(scenario.corridor)) + i
            body = int(
                np.flatnonzero(
                    (b.body_first_instance >= 0)
                    & (b.body_first_instance <= inst)
                    & (inst < b.body_first_instance + b.body_link_count)
                )[0]
            )
            link = inst - int(b.body_first_instance[body])
            self._client.changeVisualShape(body, link, rgbaColor=[*s.rgb, 1.0])

    def _state(self) -> RobotState:
        est, tr = self.estimator, self._truth
        x, y, yaw = est.mean
        return RobotState(
            position_m=np.array([x, y, 0.0]),
            velocity_mps=np.array([tr.v_mps * np.cos(yaw), tr.v_mps * np.sin(yaw), 0.0]),
            attitude_rpy_rad=np.array([0.0, 0.0, yaw]),
            angular_velocity_radps=np.array([0.0, 0.0, tr.w_radps]),
            pose_covariance=est.cov.copy(),
        )

    def _capture(self, t: float) -> Frame:
        sc = self.scenario
        assert sc is not None and self._client is not None
        r, tr = sc.robot, self._truth
        T_true = camera_pose(
            np.array([tr.x_m, tr.y_m, r.camera_height_m]), tr.yaw_rad, sc.camera, r.camera_forward_m
        )
        img = self._camera.capture(sc.camera, T_true)
        labels = img.labels
        self.scene_truth.record(t, labels, img.T_world_cam)
        tex, alias, alias_px = view_texture(
            labels, img.depth_m, self.texture_by_id, self.ambiguous_by_id, self.config.vo
        )
        per_torch = torch_saturation(self.torches, T_true, img.K, img.depth_m)
        self.last_vo = meas = measure(
            tex, alias, per_torch, tr.w_radps, self.config.vo, self._vo_rng, alias_px
        )
        self.estimator.update(tr.pose, meas)
        x, y, yaw = self.estimator.mean
        T_est = camera_pose(np.array([x, y, r.camera_height_m]), yaw, sc.camera, r.camera_forward_m)
        return Frame(t, img.rgb, img.depth_m, img.K, T_est)

    def _observe(self, cmd_vw: np.ndarray) -> Observation:
        sc = self.scenario
        assert sc is not None
        t, r, tr = self.t_s, sc.robot, self._truth
        clearance, idx = footprint_clearance(
            self.geometry.boxes, np.array([tr.x_m, tr.y_m]), r.laser_height_m
        )
        frame = None
        if t + 1e-9 >= self._next_frame_t:
            frame = self._capture(t)
            self._next_frame_t += 1.0 / sc.camera.rate_hz
        est = self.estimator.mean
        goal = np.asarray(r.goal_xy_m, dtype=float)
        if clearance < r.width_m / 2.0:
            self._outcome, self._crash_label = "crash", self.geometry.labels[idx]
        elif np.linalg.norm(est[:2] - goal) <= r.goal_tolerance_m:
            err = float(np.linalg.norm(tr.pose[:2] - goal))
            self._outcome = "goal" if err <= r.max_goal_error_m else "lost"
        elif t >= sc.time_limit_s - 1e-9:
            self._outcome = "timeout"
        ranges = laser_scan(self.geometry.boxes, tr.pose, sc.laser, r.laser_height_m)
        scan = LaserScan(ranges, beam_angles(sc.laser), float(sc.laser.max_range_m), t)
        state = self._state()
        self.log.append(t, tr.pose, est, self.estimator, self.last_vo, cmd_vw, clearance, frame)
        done = self._outcome != "running"
        if done:
            self.result = GroundEpisodeResult.from_log(
                self.log, self._outcome, self._crash_label, sc.name, goal
            )
        vo = self.last_vo
        return self._observation(
            t,
            state,
            frame,
            info={
                "true_pose": tr.pose,
                "clearance_m": clearance,
                "crash_label": self._crash_label,
                "inlier_ratio": None if vo is None else vo.inlier_ratio,
                "cov_trace": self.estimator.cov_trace,
                "vo_updated": self.estimator.updated,
            },
            scan=scan,
        )


def corridor_mission_waypoints(scenario: CorridorScenario, height_m: float = 0.0) -> np.ndarray:
    """(W, 3) reference: start, the centre-line corners between, goal [m] at ``height_m``."""
    C = [np.asarray(w.xy_m, dtype=float) for w in scenario.corridor.waypoints[1:-1]]
    pts = [np.asarray(scenario.robot.start_xy_m), *C, np.asarray(scenario.robot.goal_xy_m)]
    return np.array([[p[0], p[1], height_m] for p in pts])


__all__ = ["GroundWorld", "GroundWorldConfig", "corridor_box_groups", "corridor_mission_waypoints"]
