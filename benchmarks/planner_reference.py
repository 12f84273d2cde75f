"""The trajectory-library planner's cost evaluation as it was at commit 3adf762.

Kept beside ``bench_planner.py`` so one benchmark run times today's planner and
this reference side by side in the same process (and checks that both choose the
same primitive). It is the old code path, not a model of it:

* :func:`reference_kernel` — φ_ker by a direct sum below 20 000 (point × voxel)
  pairs, else a dual-tree ``sparse_distance_matrix`` search, after an (N, 3) box test;
* :class:`ReferenceFieldHazardCost` — one full ``predict`` per field on every point;
* :class:`ReferenceSphereKeepOutCost` — sphere depths from (N, M, 3) offsets;
* :func:`reference_sample_clearance` — unbounded distance queries;
* :func:`reference_evaluate_rollout` — the hazard term called separately on the
  samples and on the look-ahead segment;
* :class:`ReferenceObstacles` — an occupancy map's distance queries through a
  KD tree with SciPy's default options (what ``OccupancyMap`` built then);
* :func:`reference_closest` — ``ReferencePath.closest`` on (N, S, 3) offsets.

:class:`ReferencePlanner` plans with these. Nothing in ``src`` uses this module.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from dfm2._checks import as_float_array, as_points
from dfm2.disturbance import KernelTemplate, VoxelKernelField
from dfm2.mapping import OccupancyMap
from dfm2.planning import (
    FieldHazardCost,
    PlanningScene,
    ReferencePath,
    SphereKeepOutCost,
    TrajectoryLibraryPlanner,
)
from dfm2.planning.library_costs import (
    LOOKAHEAD_SAMPLES,
    CostTable,
    CostWeights,
    Feasibility,
    _weighted,
    check_points_cost,
)
from dfm2.planning.primitives import Rollout
from dfm2.types import RobotState

FloatArray = NDArray[np.float64]

_DIRECT_PAIRS_MAX = 20_000


def reference_kernel(t: KernelTemplate, X: FloatArray) -> FloatArray:
    """φ_ker (N,) of template ``t`` at X (N, 3) [m], evaluated as at 3adf762."""
    phi = np.zeros(len(X))
    Xs = X * t._scale
    lo = t._scaled_centers.min(axis=0) - t._radius
    hi = t._scaled_centers.max(axis=0) + t._radius
    idx = np.flatnonzero(np.all((Xs >= lo) & (Xs <= hi), axis=1))
    if idx.size == 0:
        return phi
    inv_l2 = 1.0 / t.length_scale_xy_m**2
    cut2 = t.cutoff_sigmas**2
    if idx.size * len(t._scaled_centers) <= _DIRECT_PAIRS_MAX:
        diff = Xs[idx, None, :] - t._scaled_centers[None, :, :]
        q = np.einsum("nvk,nvk->nv", diff, diff) * inv_l2
        k = np.exp(-0.5 * np.minimum(q, cut2 + 1.0))
        phi[idx] = np.where(q <= cut2, k, 0.0).sum(axis=1)
        return phi
    tree = getattr(t, "_reference_tree", None)
    if tree is None:
        tree = t._reference_tree = cKDTree(t._scaled_centers)  # type: ignore[attr-defined]
    pairs = cKDTree(Xs[idx]).sparse_distance_matrix(tree, t._radius, output_type="ndarray")
    q = pairs["v"] ** 2 * inv_l2
    contrib = np.where(q <= cut2, np.exp(-0.5 * q), 0.0)
    phi[idx] = np.bincount(pairs["i"], weights=contrib, minlength=idx.size)
    return phi


def reference_predict(f: VoxelKernelField, X: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``VoxelKernelField.predict(X, return_std=True)`` as at 3adf762."""
    X = as_points(X, "X", min_rows=0)
    phi = float(f.voxel_weight) * reference_kernel(f._template, X)
    mean = f.weight_mean_[0] * phi + f.weight_mean_[1]
    s = f.weight_cov_
    a_var = s[0, 0] + (float(f.instance_spread) * f.weight_mean_[0]) ** 2
    var = f.noise_var_ + a_var * phi**2 + 2.0 * s[0, 1] * phi + s[1, 1]
    return mean, np.sqrt(var)


class ReferenceFieldHazardCost(FieldHazardCost):
    """:class:`FieldHazardCost` evaluated as at 3adf762 (every field on every point)."""

    def cost(self, points: ArrayLike) -> FloatArray:
        X = as_float_array(points, "points", last_dim=3)
        lead, X = X.shape[:-1], X.reshape(-1, 3)
        total = np.zeros(len(X))
        for f in self.fields:
            mean, std = reference_predict(f, X)
            excess = mean + self.kappa * std
            if self.baseline:
                floor_std = np.sqrt(f.noise_var_ + f.weight_cov_[1, 1])
                excess -= f.offset_ + self.kappa * floor_std
            total += np.maximum(excess, 0.0)
        return total.reshape(lead)


def reference_closest(
    path: ReferencePath, points: ArrayLike, s_range_m: tuple[float, float] | None = None
) -> tuple[FloatArray, FloatArray]:
    """``ReferencePath.closest`` as at 3adf762."""
    X = as_float_array(points, "points", last_dim=3)
    lo, hi = 0.0, path.length_m
    if s_range_m is not None:
        lo, hi = (float(v) for v in s_range_m)
        lo, hi = min(max(lo, 0.0), path.length_m), min(max(hi, 0.0), path.length_m)
    lead = X.shape[:-1]
    X = X.reshape(-1, 3)
    u_lo = np.clip(lo - path._s0, 0.0, path._seg_len)
    u_hi = np.clip(hi - path._s0, 0.0, path._seg_len)
    outside = (path._s0 > hi) | (path._s0 + path._seg_len < lo)
    rel = X[:, None, :] - path.waypoints_m[None, :-1, :]
    u = np.clip(np.einsum("nsk,sk->ns", rel, path._dir), u_lo, u_hi)
    foot = rel - u[..., None] * path._dir[None]
    d2 = np.where(outside, np.inf, np.einsum("nsk,nsk->ns", foot, foot))
    j = np.argmin(d2, axis=1)
    rows = np.arange(len(X))
    s = path._s0[j] + u[rows, j]
    return s.reshape(lead), np.sqrt(d2[rows, j]).reshape(lead)


class ReferenceObstacles:
    """The nearest-obstacle distance of a map's occupied voxel centres, answered as
    ``OccupancyMap.distance_to_nearest`` did at 3adf762 (default ``cKDTree``)."""

    def __init__(self, occupancy: OccupancyMap) -> None:
        self._tree = cKDTree(occupancy.occupied_centers())

    def distance_to_nearest(self, points: ArrayLike) -> FloatArray:
        P = as_points(points, "points", min_rows=0)
        return self._tree.query(P, k=1, distance_upper_bound=np.inf)[0]


class ReferenceSphereKeepOutCost(SphereKeepOutCost):
    """:class:`SphereKeepOutCost` evaluated as at 3adf762."""

    def cost(self, points: ArrayLike) -> FloatArray:
        X = as_float_array(points, "points", last_dim=3)
        lead, X = X.shape[:-1], X.reshape(-1, 3)
        if len(self.centers_m) == 0:
            return np.zeros(lead)
        d = np.linalg.norm(X[:, None, :] - self.centers_m[None], axis=2)
        depth = np.max((self.radii_m - d) / self.radii_m, axis=1)
        inside = depth > 0
        out = np.zeros(len(X))
        if np.isinf(self.inside_cost):
            out[inside] = np.inf
        else:
            out[inside] = self.inside_cost * (1.0 + depth[inside])
        return out.reshape(lead)


def _query(obstacles: object, points: FloatArray) -> FloatArray:
    d = np.asarray(obstacles.distance_to_nearest(points), dtype=float)  # type: ignore[attr-defined]
    if d.shape != (len(points),):
        raise ValueError(f"obstacles: returned shape {d.shape}, expected ({len(points)},)")
    if np.any(np.isnan(d)):
        raise ValueError("obstacles: returned NaN distances")
    return d


def reference_sample_clearance(
    points_m: FloatArray,
    start_m: FloatArray,
    obstacles: object,
    limit_m: float | FloatArray,
    stride: int = 4,
    *,
    cap_at_start: bool = True,
) -> tuple[FloatArray, float]:
    """``dfm2.planning.clearance.sample_clearance`` as at 3adf762."""
    P, K, _ = points_m.shape
    d0 = float(_query(obstacles, start_m[None])[0])
    limit = np.asarray(limit_m, dtype=float)
    if cap_at_start:
        limit = np.minimum(limit, d0)
    if not np.isfinite(d0):
        return np.full((P, K), np.inf), d0
    clear = d0 - np.linalg.norm(points_m - start_m, axis=2)
    exact = np.zeros((P, K), bool)
    anchors = np.zeros(K, bool)
    anchors[stride - 1 :: stride] = True
    anchors[-1] = True
    ask = anchors[None, :] & (clear < limit)
    if ask.any():
        clear[ask] = _query(obstacles, points_m[ask])
        exact |= ask
    idx = np.arange(K)
    a_idx = np.flatnonzero(anchors)
    nxt = a_idx[np.minimum(np.searchsorted(a_idx, idx), len(a_idx) - 1)]
    prv = a_idx[np.maximum(np.searchsorted(a_idx, idx, side="right") - 1, 0)]
    bound = clear.copy()
    for nb in (prv, nxt):
        gap = np.linalg.norm(points_m - points_m[:, nb], axis=2)
        bound = np.maximum(bound, clear[:, nb] - gap)
    ask = ~exact & (bound < limit)
    clear = np.where(exact, clear, bound)
    if ask.any():
        clear[ask] = _query(obstacles, points_m[ask])
    return clear, d0


def reference_check_feasibility(
    points_m: FloatArray, start_m: FloatArray, weights: CostWeights, scene: PlanningScene
) -> Feasibility:
    """``dfm2.planning.library_costs.check_feasibility`` as at 3adf762."""
    obstacles, hazard = scene.obstacles, scene.hazard
    P, K, _ = points_m.shape
    h = None
    if hazard is not None:
        h = check_points_cost(hazard.cost(points_m), (P, K), "hazard")
        if np.any(h < 0):
            raise ValueError("hazard: returned negative costs (must be >= 0)")
    push = None
    if h is not None and weights.w_squeeze > 0 and getattr(hazard, "displaces_m", False):
        push = np.where(np.isinf(h), 0.0, h)
    if obstacles is None:
        clear, d0 = np.full((P, K), np.inf), np.inf
    else:
        limit = weights.clearance_m + (0.0 if push is None else push)
        clear, d0 = reference_sample_clearance(
            points_m, start_m, obstacles, limit, cap_at_start=push is None
        )
    min_clear = clear.min(axis=1)
    collision = min_clear < min(weights.clearance_m, d0)
    z, z0 = points_m[..., 2], start_m[2]
    low = (z < weights.min_altitude_m) & (z < z0)
    high = (z > weights.max_altitude_m) & (z > z0)
    altitude = np.any(low | high, axis=1)
    squeeze = np.zeros(P)
    if push is not None and np.isfinite(d0):
        room = np.minimum(clear, limit) - min(weights.clearance_m, d0)
        squeeze = np.maximum(push - room, 0.0).mean(axis=1)
    if h is None:
        return Feasibility(collision, altitude, np.zeros(P, bool), None, min_clear, squeeze)
    return Feasibility(collision, altitude, np.any(np.isinf(h), axis=1), h, min_clear, squeeze)


def reference_evaluate_rollout(
    rollout: Rollout,
    scene: PlanningScene,
    u_prev_mps: FloatArray,
    weights: CostWeights,
    max_speed_mps: float,
) -> CostTable:
    """``dfm2.planning.library_costs.evaluate_rollout`` as at 3adf762."""
    reference, hazard = scene.reference, scene.hazard
    X = rollout.positions_m
    P = X.shape[0]
    start, future = X[0, 0], X[:, 1:]
    horizon = float(rollout.times_s[-1])
    f = reference_check_feasibility(future, start, weights, scene)
    s0 = float(reference_closest(reference, start)[0])
    reach = float(np.sqrt(np.max(np.sum((future - start) ** 2, axis=2))))
    s_f, dist_f = reference_closest(reference, future, (s0 - reach, s0 + reach))
    deviation = dist_f.mean(axis=1)
    progress = -(s_f[:, -1] - s0) / (max_speed_mps * horizon)
    smoothness = np.linalg.norm(rollout.commands_mps[:, 0] - u_prev_mps, axis=1) / max_speed_mps
    if f.hazard is None:
        haz = np.zeros(P)
    else:
        h = np.where(np.isinf(f.hazard), 0.0, f.hazard)
        if weights.hazard_lookahead_m > 0 and hazard is not None:
            s_end = s_f[:, -1]
            step = reference.point_at(s_end + weights.hazard_lookahead_m)
            step = step - reference.point_at(s_end)
            dt = float(rollout.times_s[-1] - rollout.times_s[-2])
            vz = (future[:, -1, 2] - future[:, -2, 2]) / dt
            step[:, 2] += vz * weights.hazard_lookahead_m / max_speed_mps
            a = np.linspace(0.0, 1.0, LOOKAHEAD_SAMPLES + 1)[1:, None]
            line = future[:, -1, None] + a[None] * step[:, None]
            line[..., 2] = np.clip(line[..., 2], weights.min_altitude_m, weights.max_altitude_m)
            h_go = check_points_cost(hazard.cost(line), line.shape[:2], "hazard")
            h = np.concatenate([h, np.where(np.isinf(h_go), 0.0, h_go)], axis=1)
        haz = np.where(f.forbidden, np.inf, h.mean(axis=1))
    total = (
        _weighted(weights.w_deviation, deviation)
        + _weighted(weights.w_progress, progress)
        + _weighted(weights.w_smoothness, smoothness)
        + _weighted(weights.w_hazard, haz)
        + _weighted(weights.w_squeeze, f.squeeze)
    )
    return CostTable(
        f.collision,
        f.altitude,
        f.forbidden,
        f.min_clearance_m,
        deviation,
        progress,
        smoothness,
        haz,
        f.squeeze,
        total,
    )


class ReferencePlanner(TrajectoryLibraryPlanner):
    """:class:`TrajectoryLibraryPlanner` whose :meth:`evaluate` is the 3adf762 one."""

    def evaluate(
        self, state: RobotState, t_s: float, scene: PlanningScene
    ) -> tuple[Rollout, CostTable]:
        p = as_float_array(state.position_m, "state.position_m", ndim=1, last_dim=3)
        v = as_float_array(state.velocity_mps, "state.velocity_mps", ndim=1, last_dim=3)
        t = float(t_s)
        s0, _ = reference_closest(scene.reference, p)
        tangent = scene.reference.tangent_at(s0)
        heading = math.atan2(tangent[1], tangent[0])
        rollout = self.library.rollout(p, v, heading, self.history, t)
        prev = self.committed
        u_prev = v if prev is None or prev.status == "hold" else prev.command_at(t)
        max_speed = self.library.config.max_speed_mps
        costs = reference_evaluate_rollout(rollout, scene, u_prev, self._weights, max_speed)
        return rollout, costs


def reference_hazard(hazard: object) -> object:
    """The reference counterpart of a hazard term (field and sphere terms are
    re-evaluated the old way; other terms are unchanged)."""
    if isinstance(hazard, FieldHazardCost):
        return ReferenceFieldHazardCost(
            hazard.fields, hazard.kappa, hazard.baseline, hazard.displaces_m
        )
    if isinstance(hazard, SphereKeepOutCost):
        return ReferenceSphereKeepOutCost(hazard.centers_m, hazard.radii_m, hazard.inside_cost)
    return hazard
