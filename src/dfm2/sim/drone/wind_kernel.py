"""Compiled (numba) evaluation of the hazard wind field (models: :mod:`dfm2.sim.drone.wind`).

PyFlyt asks for the wind at every physics step (240 Hz) for a handful of points, so
a NumPy formulation — two dozen small array operations per hazard kind — spent
most of its time in call overhead. This kernel walks the points and the hazards'
constant tables once, and skips a hazard wherever the model gives exactly zero
(behind its outlet plane, beyond its reach) before any transcendental function.

It gives the numbers of the NumPy formulation (kept as the reference in
``tests/sim/drone/test_drone_wind_kernel.py``): the same operations on the same
operands, the three-term dot products summed in the order ``np.einsum`` sums them
((x0 + x2) + x1 on x86-64 builds), the hazards summed in order, jets before windows.
On a build whose ``np.exp``/``np.sin`` are not the C library's (AVX-512 SVML) the two
agree to within floating-point rounding instead of bit for bit.

numba comes with the ``sim`` extra; the kernel is compiled on first use and cached
on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

JET_COLS = 11
"""Columns of a jet table row: origin (3), axis (3), U0, L_c, σ0, spread, reach."""
WINDOW_COLS = 19
"""Columns of a window table row: origin (3), axis (3), lateral (3), U0, half width,
half height, edge, gust fraction, gust period, φ1, φ2, decay length, reach."""

FLUSH_MPS = 1e-9
"""Components of the summed wind below this are returned as exactly 0."""


@numba.njit(cache=True, nogil=True, inline="always")
def _dot3(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float) -> float:
    """a · b summed as ``np.einsum`` sums three terms."""
    return (a0 * b0 + a2 * b2) + a1 * b1


@numba.njit(cache=True, nogil=True)
def hazard_wind(
    t_s: float, positions: FloatArray, jets: FloatArray, windows: FloatArray
) -> FloatArray:
    """Air velocity (n, 3) [m/s, world ENU] at positions (n, 3) [m] and time t_s [s].

    jets: (J, ``JET_COLS``), windows: (W, ``WINDOW_COLS``) constant tables (either
    may have no rows). Components with magnitude below ``FLUSH_MPS`` are set to 0.
    """
    n_win = windows.shape[0]
    scale = np.empty(n_win)  # gust factor U(t)/U0 of each window
    for w in range(n_win):
        phase = 2.0 * np.pi * t_s / windows[w, 14]
        g = 0.6 * math.sin(phase + windows[w, 15]) + 0.4 * math.sin(2.7 * phase + windows[w, 16])
        scale[w] = 1.0 + windows[w, 13] * g
    out = np.empty((positions.shape[0], 3))
    for i in range(positions.shape[0]):
        px, py, pz = positions[i, 0], positions[i, 1], positions[i, 2]
        jx = jy = jz = 0.0
        for j in range(jets.shape[0]):
            row = jets[j]
            rx, ry, rz = px - row[0], py - row[1], pz - row[2]
            ax, ay, az = row[3], row[4], row[5]
            s = _dot3(rx, ry, rz, ax, ay, az)  # axial distance [m]
            if not (s >= 0.0 and s <= row[10]):  # behind the outlet or beyond reach: 0
                continue
            qx, qy, qz = rx - s * ax, ry - s * ay, rz - s * az
            r2 = _dot3(qx, qy, qz, qx, qy, qz)
            centre = row[6] * min(1.0, row[7] / max(s, 1e-9))
            sigma = row[8] + row[9] * s
            speed = centre * math.exp(-0.5 * r2 / (sigma * sigma))
            jx += speed * ax
            jy += speed * ay
            jz += speed * az
        wx = wy = wz = 0.0
        for w in range(n_win):
            row = windows[w]
            rx, ry, rz = px - row[0], py - row[1], pz - row[2]
            ax, ay, az = row[3], row[4], row[5]
            s = _dot3(rx, ry, rz, ax, ay, az)
            if not (s >= 0.0 and s <= row[18]):
                continue
            lat = abs(_dot3(rx, ry, rz, row[6], row[7], row[8]))
            out_lat = max(lat - row[10], 0.0)
            out_vert = max(abs(rz) - row[11], 0.0)
            edge = row[12]
            profile = math.exp(-0.5 * (out_lat * out_lat + out_vert * out_vert) / (edge * edge))
            speed = row[9] * scale[w] * profile * math.exp(-s / row[17])
            wx += speed * ax
            wy += speed * ay
            wz += speed * az
        out[i, 0] = _flush(jx + wx)
        out[i, 1] = _flush(jy + wy)
        out[i, 2] = _flush(jz + wz)
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _flush(v: float) -> float:
    return 0.0 if abs(v) < FLUSH_MPS else v
