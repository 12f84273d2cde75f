"""Dynamic Window Approach (DWA) local planner for a differential-drive ground robot
(paper §VII: laser-scan collision avoidance plus the DFM2 disturbance cost as an
artificial potential field).

API (kept stable; the ground-robot simulation calls it)::

    planner = DWAPlanner(DWAConfig())
    obstacles_xy = scan_to_points(ranges_m, angles_rad, pose_xy_yaw, max_range_m)  # (M, 2)
    plan = planner.plan(pose_xy_yaw, velocity_vw, goal_xy, obstacles_xy,
                        hazard_cost=None, reference_xy=None)
    v_mps, w_rps = plan.command_vw          # apply for one control period dt_s
    plan.status                             # "ok" | "reached" | "blocked"
    plan.rollout                            # (T, 3) predicted [x_m, y_m, yaw_rad]
    plan.to_plan(t_s)                       # dfm2.planning.Plan (3-D), for the monitor's ν

Frames and units: world frame ENU, positions [m], yaw [rad] about +z (0 = +x,
counter-clockwise positive), forward speed v [m/s], yaw rate w [rad/s], times [s].
A pose is (x_m, y_m, yaw_rad); a velocity is (v_mps, w_rps) in the robot frame.

One cycle, all S = v_samples × w_samples candidates in one batch (docs/dwa.md):
(1) the dynamic window: v, w reachable from the current velocity within dt_s under
the acceleration limits, clipped to the speed limits, sampled on a grid; (2) exact
arc rollouts of each constant (v, w) over horizon_s, (S, T, 3); (3) a rollout is
infeasible if a sample k ≥ 1 comes closer to an obstacle point (cKDTree) than
min(robot_radius + safety_margin, clearance now), or its hazard cost is ``inf``;
(4) cost Σ w·term over heading, goal, clearance, speed, path, hazard; (5) the
cheapest feasible candidate (``"ok"``); a stop within goal_tolerance_m of the goal
(``"reached"``); stop / rotate in place toward the target when nothing is
feasible (``"blocked"``), as close to (0, ±max_yaw_rate) as the window allows.

The hazard term takes the same :class:`~dfm2.planning.base.HazardCost` objects as
the drone's trajectory-library planner (:class:`FieldHazardCost` over learned
``VoxelKernelField`` s, :class:`SumCost`, …), on the samples lifted to 3-D at
``hazard_height_m`` (the sensor height): the exposure Σ h·ds [signal·m] along the
rollout *and on to the target in a straight line*, over the reach v_max·horizon.
The continuation keeps stopping in front of a hazard from looking free (waiting
defers the exposure, it avoids none), so a strong field makes the robot drive
around it instead of stalling; ``hazard_to_target=False`` gives the library
planner's plain mean per-sample cost. The learned covariance-inflation field thus
acts as the paper's artificial potential field.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from dfm2._checks import as_float_array, check_positive
from dfm2.planning.base import KEEP_OUT_COST, HazardCost
from dfm2.planning.dwa_config import TERMS, DWAConfig, DWAPlan
from dfm2.planning.reference import ReferencePath

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["TERMS", "DWAConfig", "DWAPlan", "DWAPlanner", "rollout_unicycle", "scan_to_points"]


def _reference(reference_xy: ArrayLike) -> ReferencePath:
    """The (K, 2) reference polyline [m] as a ReferencePath at z = 0."""
    r = as_float_array(reference_xy, "reference_xy", ndim=2, last_dim=2, min_rows=2)
    try:
        return ReferencePath(np.column_stack([r, np.zeros(len(r))]))
    except ValueError:
        raise ValueError("reference_xy: all points coincide; the path has zero length") from None


def _wrap(angle: FloatArray) -> FloatArray:
    """Angles wrapped to [−π, π)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def rollout_unicycle(
    pose_xy_yaw: FloatArray, v: FloatArray, w: FloatArray, t: FloatArray
) -> FloatArray:
    """(S, T, 3) exact unicycle poses for constant (v, w) (S,) [m/s, rad/s] from
    pose (3,) at times t (T,) [s]: the chord of each arc is v·t·sinc(w·t/2)."""
    half = 0.5 * w[:, None] * t[None, :]  # (S, T)
    chord = v[:, None] * t[None, :] * np.sinc(half / np.pi)
    mid = pose_xy_yaw[2] + half
    x = pose_xy_yaw[0] + chord * np.cos(mid)
    y = pose_xy_yaw[1] + chord * np.sin(mid)
    return np.stack([x, y, pose_xy_yaw[2] + 2.0 * half], axis=-1)


class DWAPlanner:
    """Dynamic Window Approach over a (v, w) grid, all rollouts in one batch
    (see the module docstring for the cycle and :class:`DWAConfig` for settings).

    ``last_status`` holds the status of the last :meth:`plan` call.
    """

    def __init__(self, config: DWAConfig | None = None) -> None:
        self.config = config or DWAConfig()
        self.last_status = "ok"
        self._times = self.config.times_s

    def window(self, velocity_vw: ArrayLike) -> tuple[tuple[float, float], tuple[float, float]]:
        """((v_lo, v_hi), (w_lo, w_hi)): the dynamic window reachable from the
        current (v_mps, w_rps) within dt_s (velocity first clipped to the limits)."""
        c = self.config
        v0, w0 = as_float_array(velocity_vw, "velocity_vw", ndim=1, last_dim=2)
        v0 = min(max(v0, c.min_speed_mps), c.max_speed_mps)
        w0 = min(max(w0, -c.max_yaw_rate_rps), c.max_yaw_rate_rps)
        dv, dw = c.max_accel_mps2 * c.dt_s, c.max_yaw_accel_rps2 * c.dt_s
        v_win = (max(c.min_speed_mps, v0 - dv), min(c.max_speed_mps, v0 + dv))
        w_win = (max(-c.max_yaw_rate_rps, w0 - dw), min(c.max_yaw_rate_rps, w0 + dw))
        return v_win, w_win

    def plan(
        self,
        pose_xy_yaw: ArrayLike,
        velocity_vw: ArrayLike,
        goal_xy: ArrayLike,
        obstacle_points_xy: ArrayLike,
        hazard_cost: HazardCost | None = None,
        reference_xy: ArrayLike | None = None,
    ) -> DWAPlan:
        """Choose (v, w) for the next control period.

        pose_xy_yaw: (3,) robot pose [m, m, rad], world. velocity_vw: (2,) current
        (v_mps, w_rps). goal_xy: (2,) goal [m]. obstacle_points_xy: (M, 2) obstacle
        points [m], world (e.g. from :func:`scan_to_points`; M = 0 allowed).
        hazard_cost: optional :class:`HazardCost` on (..., 3) points. reference_xy:
        optional (K, 2) reference polyline [m], K ≥ 2, ideally ending at the goal.
        """
        c = self.config
        pose = as_float_array(pose_xy_yaw, "pose_xy_yaw", ndim=1, last_dim=3)
        goal = as_float_array(goal_xy, "goal_xy", ndim=1, last_dim=2)
        obs = as_float_array(obstacle_points_xy, "obstacle_points_xy")
        obs = as_float_array(
            obs.reshape(0, 2) if obs.size == 0 else obs, "obstacle_points_xy", ndim=2, last_dim=2
        )
        if hazard_cost is not None and not isinstance(hazard_cost, HazardCost):
            raise ValueError(f"hazard_cost: has no cost(points) method ({hazard_cost!r})")
        ref = None if reference_xy is None else _reference(reference_xy)
        (v_lo, v_hi), (w_lo, w_hi) = self.window(velocity_vw)
        v_grid = np.linspace(v_lo, v_hi, c.v_samples)
        w_grid = np.linspace(w_lo, w_hi, c.w_samples)
        cand = np.stack(np.meshgrid(v_grid, w_grid, indexing="ij"), axis=-1).reshape(-1, 2)
        rolls = rollout_unicycle(pose, cand[:, 0], cand[:, 1], self._times)  # (S, T, 3)
        future = rolls[:, 1:, :]  # (S, K = T-1, 3): t = 0 is the robot itself
        S, K = future.shape[:2]

        if len(obs):  # clearance of every future sample, one KD-tree query
            tree = cKDTree(obs)
            d_now = float(tree.query(pose[:2])[0])
            clearance = tree.query(future[..., :2].reshape(-1, 2))[0].reshape(S, K).min(axis=1)
        else:
            d_now, clearance = math.inf, np.full(S, np.inf)
        limit = min(c.robot_radius_m + c.safety_margin_m, d_now)
        feasible = clearance >= limit - 1e-9

        target = self._target(pose, goal, ref)
        to_t = target[None, :] - rolls[:, -1, :2]
        dist_end = np.linalg.norm(to_t, axis=1)
        heading = np.abs(_wrap(np.arctan2(to_t[:, 1], to_t[:, 0]) - rolls[:, -1, 2])) / np.pi
        reach_m = c.max_speed_mps * c.horizon_s
        terms = {  # no bearing right at the target: heading fades out within 2 tolerances
            "heading": heading * np.clip(dist_end / (2.0 * c.goal_tolerance_m), 0.0, 1.0),
            "goal": dist_end / reach_m,
            "clearance": 1.0 - np.clip((clearance - limit) / c.clearance_scale_m, 0.0, 1.0),
            "speed": (c.max_speed_mps - cand[:, 0]) / c.max_speed_mps,
            "path": np.zeros(S),
            "hazard": np.zeros(S),
        }
        if ref is not None:
            s_now = float(ref.closest(np.r_[pose[:2], 0.0])[0])
            reach = max(-c.min_speed_mps, c.max_speed_mps) * c.horizon_s
            pts = np.concatenate([future[..., :2], np.zeros((S, K, 1))], axis=-1)
            _, dev = ref.closest(pts, s_range_m=(s_now - reach, s_now + reach))
            terms["path"] = dev.mean(axis=1) / c.path_scale_m
        if hazard_cost is not None:
            exposure, forbidden = self._hazard(hazard_cost, future, cand[:, 0], target)
            feasible &= ~forbidden
            terms["hazard"] = np.where(forbidden, np.inf, exposure / reach_m)
        total = np.zeros(S)
        for name in TERMS:
            if (w := getattr(c, f"w_{name}")) > 0:  # 0 · inf would be NaN
                total = total + w * terms[name]
        total = np.where(feasible, total, np.inf)

        index, cmd = -1, (0.0, 0.0)
        if math.hypot(*(goal - pose[:2])) <= c.goal_tolerance_m:
            status = "reached"
        elif np.any(feasible):
            status, index = "ok", int(np.argmin(total))
            cmd = (float(cand[index, 0]), float(cand[index, 1]))
        else:  # stop and turn toward the target, as far as the window allows
            err = float(_wrap(np.arctan2(*(target - pose[:2])[::-1]) - pose[2]))
            status, cmd = "blocked", (0.0, math.copysign(c.max_yaw_rate_rps, err))
        if index < 0:
            cmd = (min(max(cmd[0], v_lo), v_hi), min(max(cmd[1], w_lo), w_hi))
            rollout = rollout_unicycle(pose, np.array([cmd[0]]), np.array([cmd[1]]), self._times)[0]
        else:
            rollout = rolls[index]
        self.last_status = status
        cmd_vw = np.array(cmd, dtype=float)
        args = (cmd_vw, rollout, self._times.copy(), status, index, target, cand, rolls)
        return DWAPlan(*args, feasible, clearance, terms, total)

    def _hazard(
        self, hazard_cost: HazardCost, future: FloatArray, v: FloatArray, target: FloatArray
    ) -> tuple[FloatArray, BoolArray]:
        """(S,) hazard exposure [signal units · m] and (S,) forbidden flags (``inf``
        at a rollout sample). Exposure = Σ h·ds over the rollout samples, plus (with
        ``hazard_to_target``) over T points on the straight line from the rollout's
        end to the target, those capped at KEEP_OUT_COST (only the rollout itself
        can be forbidden); without it, mean h over the rollout × reach."""
        c = self.config
        S, K = future.shape[:2]
        n = len(self._times) if c.hazard_to_target else 0
        end = future[:, -1, :2]
        u = (np.arange(n) + 1.0) / max(n, 1)  # (n,) in (0, 1]
        line = end[:, None, :] + u[None, :, None] * (target - end)[:, None, :]  # (S, n, 2)
        xy = np.concatenate([future[..., :2], line], axis=1)
        pts = np.concatenate([xy, np.full((S, K + n, 1), c.hazard_height_m)], axis=-1)
        h = np.asarray(hazard_cost.cost(pts), dtype=float)
        if h.shape != (S, K + n) or np.any(np.isnan(h)) or np.any(h < 0):
            raise ValueError(
                f"hazard_cost: must return ({S}, {K + n}) non-negative costs, got shape {h.shape}"
            )
        forbidden = np.isinf(h[:, :K]).any(axis=1)
        roll = np.where(np.isinf(h[:, :K]), 0.0, h[:, :K])  # forbidden rows are dropped anyway
        if not c.hazard_to_target:
            return roll.mean(axis=1) * c.max_speed_mps * c.horizon_s, forbidden
        rest = np.minimum(h[:, K:], KEEP_OUT_COST).sum(axis=1)
        rest_ds = np.linalg.norm(target - end, axis=1) / n
        return roll.sum(axis=1) * np.abs(v) * c.rollout_dt_s + rest * rest_ds, forbidden

    def _target(self, pose: FloatArray, goal: FloatArray, ref: ReferencePath | None) -> FloatArray:
        """The goal, or the reference point lookahead_m ahead of the robot's
        projection while the goal is farther than lookahead_m."""
        if ref is None or math.hypot(*(goal - pose[:2])) <= self.config.lookahead_m:
            return goal.copy()
        s_now = float(ref.closest(np.r_[pose[:2], 0.0])[0])
        return ref.point_at(s_now + self.config.lookahead_m)[:2]

    def __repr__(self) -> str:
        c = self.config
        return f"DWAPlanner(S={c.v_samples * c.w_samples}, T={len(self._times)})"


def scan_to_points(
    ranges_m: ArrayLike,
    angles_rad: ArrayLike,
    pose_xy_yaw: ArrayLike,
    max_range_m: float,
    min_range_m: float = 0.0,
) -> FloatArray:
    """(M, 2) world-frame obstacle points [m] from a planar laser scan.

    ranges_m: (B,) ranges [m] (≥ 0; NaN / inf = no return); angles_rad: (B,) beam
    angles [rad] in the robot frame (0 = forward, counter-clockwise positive);
    pose_xy_yaw: (3,) robot pose [m, m, rad], world; returns at or beyond
    max_range_m [m] or at or below min_range_m [m] are dropped (no hit).
    """
    r = as_float_array(ranges_m, "ranges_m", ndim=1, allow_nonfinite=True)
    a = as_float_array(angles_rad, "angles_rad", ndim=1)
    if len(a) != len(r):
        raise ValueError(
            f"angles_rad: has {len(a)} beams but ranges_m has {len(r)}; they must match"
        )
    if np.any(r < 0):  # NaN compares False: a NaN is a missing return, not an error
        raise ValueError(f"ranges_m: contains {int(np.count_nonzero(r < 0))} negative range(s)")
    pose = as_float_array(pose_xy_yaw, "pose_xy_yaw", ndim=1, last_dim=3)
    r_max = check_positive(max_range_m, "max_range_m")
    r_min = check_positive(min_range_m, "min_range_m", allow_zero=True)
    if r_min >= r_max:
        raise ValueError(f"min_range_m: must be < max_range_m ({r_max}), got {min_range_m!r}")
    hit = np.isfinite(r) & (r > r_min) & (r < r_max)
    ang = pose[2] + a[hit]
    return np.column_stack([pose[0] + r[hit] * np.cos(ang), pose[1] + r[hit] * np.sin(ang)])
