"""Compiled (numba) point-to-box distances of :class:`dfm2.sim.core.geometry.BoxSet`.

The drone world asks for one point's distance to every box each control step (the
boxes that could be reached, then the crash check at every substep, then the
clearance): a dozen NumPy operations over (1, B, 3) arrays, ≈ 35–80 µs of call
overhead each time. These loops give the same numbers as the NumPy formulation
(``BoxSet._signed_distance_numpy``) bit for bit: the same operations in the same
order (the norm summed x, y, z as ``np.add.reduce`` sums), NaN propagated as
``np.maximum``/``np.minimum`` do, the first of equal minima as ``np.argmin``.
``tests/sim/core/test_box_kernels.py`` checks both.

numba comes with the ``sim`` extra; without it both names are None and the NumPy
formulation runs. Compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

try:
    import numba
except ImportError:  # pragma: no cover - numba comes with the sim extra
    numba = None

FloatArray = NDArray[np.float64]


def _distance(
    px: float,
    py: float,
    pz: float,
    b: int,
    centers: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    half: FloatArray,
) -> float:
    """Signed distance [m] from (px, py, pz) to box b (< 0 inside)."""
    dx, dy, dz = px - centers[b, 0], py - centers[b, 1], pz - centers[b, 2]
    c, s = cos_yaw[b], sin_yaw[b]
    q0 = abs(c * dx + s * dy) - half[b, 0]
    q1 = abs(-s * dx + c * dy) - half[b, 1]
    q2 = abs(dz) - half[b, 2]
    m0 = 0.0 if q0 < 0.0 else q0  # np.maximum(q, 0): NaN stays NaN
    m1 = 0.0 if q1 < 0.0 else q1
    m2 = 0.0 if q2 < 0.0 else q2
    outside = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    top = q0 if (q0 >= q1 or q0 != q0) else q1  # q.max(axis=-1), NaN-propagating
    top = top if (top >= q2 or top != top) else q2
    inside = top if (top <= 0.0 or top != top) else 0.0  # np.minimum(top, 0)
    return outside + inside


def _signed_distance(
    points: FloatArray,
    centers: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    half: FloatArray,
) -> FloatArray:
    """(N, B) signed distances [m] of points (N, 3) to boxes (centres (B, 3), yaw
    cosines and sines (B,), half sizes (B, 3))."""
    out = np.empty((points.shape[0], centers.shape[0]))
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        for b in range(centers.shape[0]):
            out[i, b] = _distance(px, py, pz, b, centers, cos_yaw, sin_yaw, half)
    return out


def _nearest(
    points: FloatArray,
    centers: FloatArray,
    cos_yaw: FloatArray,
    sin_yaw: FloatArray,
    half: FloatArray,
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Distance (N,) [m] to the nearest of B ≥ 1 boxes and its index (N,)."""
    dist = np.empty(points.shape[0])
    idx = np.empty(points.shape[0], np.int64)
    for i in range(points.shape[0]):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        best, arg = np.inf, -1
        for b in range(centers.shape[0]):
            d = _distance(px, py, pz, b, centers, cos_yaw, sin_yaw, half)
            if arg < 0 or (best == best and (d < best or d != d)):  # np.argmin: first NaN
                best, arg = d, b
        dist[i], idx[i] = best, arg
    return dist, idx


signed_distance: Callable[..., FloatArray] | None = None
nearest: Callable[..., tuple[FloatArray, NDArray[np.int64]]] | None = None
if numba is not None:
    _distance = numba.njit(cache=True, nogil=True, inline="always")(_distance)
    signed_distance = numba.njit(cache=True, nogil=True)(_signed_distance)
    nearest = numba.njit(cache=True, nogil=True)(_nearest)
