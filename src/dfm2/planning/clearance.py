"""Obstacle clearance of rollout samples with few distance queries, exact where it matters.

The distance to the nearest obstacle, d(x), is 1-Lipschitz: d(x) ≥ d(a) − ‖x − a‖
for any anchor a. A sample whose lower bound already reaches the collision limit
cannot collide and needs no query. :func:`sample_clearance` queries in three
batched rounds:

1. the robot's position (d0) — every sample within d0 − limit of it is clear;
2. every ``stride``-th sample of each primitive (and its last) not cleared by (1);
3. the remaining samples whose bound from (1) and their two neighbouring round-2
   anchors is still below the limit.

The result is exact for every sample below the limit (so collision decisions
match a brute-force query exactly) and a valid lower bound ≥ limit elsewhere. In
open space most samples are cleared by (1)–(2); in clutter it costs at most
1 + 1/stride times the brute-force query. KD-tree maps on regular voxel grids are
slow per query when the nearest obstacle is far (many equidistant voxels), which
is exactly when the bound prunes best.

Obstacles that offer ``distance_to_nearest_below(points, bound_m)`` (exact below
the bound, anything ≥ it elsewhere: :class:`~dfm2.mapping.OccupancyMap`,
:class:`~dfm2.planning.PointObstacles`) are asked in rounds (2)–(3) only as far as
each sample's limit — a bounded KD-tree search stops early — in a few groups of
similar limits (each asked up to its largest). What is farther than that comes
back as the bound, a lower bound ≥ the limit, as the module promises.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dfm2.planning.base import ObstacleDistance

FloatArray = NDArray[np.float64]

__all__ = ["sample_clearance"]


# Samples asked with a bound are grouped by limit: [b, 2b], (2b, 4b], (4b, 8b], > 8b
# for the smallest limit b (each group asked up to its largest limit).
_BOUND_GROUPS = 4


def _checked(d: object, n: int) -> FloatArray:
    a = np.asarray(d, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"obstacles: returned shape {a.shape}, expected ({n},)")
    if np.any(np.isnan(a)):
        raise ValueError("obstacles: returned NaN distances")
    return a


def _query(
    obstacles: ObstacleDistance, points: FloatArray, bound_m: FloatArray | None = None
) -> FloatArray:
    """Validated distances (N,) [m] for points (N, 3) (≤ 0 inside an obstacle).

    With ``bound_m`` (N,) and obstacles that answer bounded queries: exact where the
    distance is below each point's bound, a lower bound ≥ it elsewhere."""
    below = getattr(obstacles, "distance_to_nearest_below", None)
    if bound_m is None or below is None or not bound_m.min() > 0:
        return _checked(obstacles.distance_to_nearest(points), len(points))
    out = np.empty(len(points))
    level = np.ceil(np.log2(bound_m / bound_m.min())).astype(int) - 1
    group = np.clip(level, 0, _BOUND_GROUPS - 1)
    for g in range(_BOUND_GROUPS):
        rows = np.flatnonzero(group == g)
        if rows.size:
            top = float(bound_m[rows].max())
            out[rows] = np.minimum(_checked(below(points[rows], top), rows.size), top)
    return out


def _norm(cols: FloatArray, to: FloatArray) -> FloatArray:
    """‖x − to‖ (P, K) for points given as coordinate planes cols (3, P, K) (the same
    values as ``np.linalg.norm`` over (P, K, 3) rows, several times faster)."""
    d = cols[0] - to[0]
    d *= d
    for k in (1, 2):
        e = cols[k] - to[k]
        e *= e
        d += e
    return np.sqrt(d, out=d)


def sample_clearance(
    points_m: FloatArray,
    start_m: FloatArray,
    obstacles: ObstacleDistance,
    limit_m: float | FloatArray,
    stride: int = 4,
    *,
    cap_at_start: bool = True,
) -> tuple[FloatArray, float]:
    """Clearance (P, K) [m] of future samples (P, K, 3) of trajectories starting at
    ``start_m`` (3,), and the clearance d0 [m] of the start.

    Entries are exact where the clearance is below min(limit_m, d0) and lower
    bounds at or above it elsewhere (see module doc). ``limit_m`` is one limit or
    one per sample (P, K) (the squeeze term needs exact clearance only as far as
    each sample's predicted push). With ``cap_at_start=False`` entries are exact
    below limit_m itself, however close the start is.
    """
    if int(stride) != stride or stride < 1:
        raise ValueError(f"stride: must be an integer >= 1, got {stride!r}")
    P, K, _ = points_m.shape
    d0 = float(_query(obstacles, start_m[None])[0])
    limit = np.asarray(limit_m, dtype=float)
    if cap_at_start:
        limit = np.minimum(limit, d0)
    if not np.isfinite(d0):  # nothing occupied anywhere
        return np.full((P, K), np.inf), d0
    cols = np.ascontiguousarray(np.moveaxis(points_m, 2, 0))  # (3, P, K): fast norms
    clear = d0 - _norm(cols, start_m[:, None, None])  # (P, K) bound from the start
    exact = np.zeros((P, K), bool)
    # Round 2: anchors.
    anchors = np.zeros(K, bool)
    anchors[stride - 1 :: stride] = True
    anchors[-1] = True
    limits = np.broadcast_to(limit, (P, K))
    ask = anchors[None, :] & (clear < limit)
    if ask.any():
        clear[ask] = _query(obstacles, points_m[ask], limits[ask])
        exact |= ask
    # Round 3: samples between anchors, bounded by their neighbouring anchors.
    idx = np.arange(K)
    a_idx = np.flatnonzero(anchors)
    nxt = a_idx[np.minimum(np.searchsorted(a_idx, idx), len(a_idx) - 1)]
    prv = a_idx[np.maximum(np.searchsorted(a_idx, idx, side="right") - 1, 0)]
    bound = clear.copy()
    for nb in (prv, nxt):  # two neighbours, each a (P, K) array op
        bound = np.maximum(bound, clear[:, nb] - _norm(cols, cols[:, :, nb]))
    ask = ~exact & (bound < limit)
    clear = np.where(exact, clear, bound)
    if ask.any():
        clear[ask] = _query(obstacles, points_m[ask], limits[ask])
    return clear, d0
