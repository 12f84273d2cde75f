"""Free-space ray traversal of the occupancy map: the voxels rays pass through.

Each ray r starts at ``origin`` and is sampled at ``j · step`` [m] along its unit
direction ``dirs[r]`` for j = 0 … n[r] - 1; a sample at p lies in voxel
``floor(p · (1 / voxel_size_m))``. :func:`traverse` returns the sorted unique int64
keys (:func:`dfm2.mapping.voxel_keys.pack_keys`) of the voxels the samples fall in.

Two implementations give the same keys: a compiled loop (numba) that walks each
ray once, drops repeats of the previous voxel on the fly and, when the rays'
bounding box is small (the usual camera frustum), collects the distinct voxels in
a bitmap read out in key order, so nothing is sorted; and the NumPy formulation
(every sample as an array row, then ``np.unique``), used where numba is not
installed (it comes with the ``sim`` extra) or when asked (``compiled=False``).
Both compute a sample's coordinates with the same operations (``origin + dir ·
(j · step)``, then ``· (1 / voxel)``), so they find the same voxels bit for bit;
``tests/mapping/test_mapping_ray_traversal.py`` checks it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from dfm2.mapping.voxel_keys import pack_keys

try:
    import numba
except ImportError:  # numba comes with the sim extra; without it NumPy traverses
    numba = None

BITMAP_CELLS_PER_SAMPLE = 4
"""The bitmap path runs while the bounding box has at most this many voxels per
distinct sample (plus 2¹⁶): its cost stays proportional to the rays' length."""


def traverse(
    origin: NDArray[np.float64],
    dirs: NDArray[np.float64],
    n: NDArray[np.int64],
    step_m: float,
    voxel_size_m: float,
    *,
    compiled: bool = True,
) -> NDArray[np.int64]:
    """Sorted unique keys of the voxels holding the samples of rays from ``origin``
    (3,) [m] along unit ``dirs`` (R, 3), ``n`` (R,) samples each, ``step_m`` apart:
    walked by the compiled loop where numba is installed and ``compiled``, else as
    NumPy array operations over all samples at once."""
    if int(n.sum()) == 0:
        return np.zeros(0, np.int64)
    inv_voxel = 1.0 / voxel_size_m
    if compiled and _walk is not None:
        o = np.ascontiguousarray(origin, dtype=np.float64)
        d = np.ascontiguousarray(dirs, dtype=np.float64)
        ijk, distinct = _walk(o, d, n.astype(np.int64), float(step_m), inv_voxel)
        keys = pack_keys(ijk)
        return keys if distinct else np.unique(keys)
    ray = np.repeat(np.arange(n.size), n)
    j = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    pts = origin + dirs[ray] * (j * step_m)[:, None]
    k = pack_keys(np.floor(pts * inv_voxel).astype(np.int64))
    k = k[np.r_[True, k[1:] != k[:-1]]]  # ~2 samples per voxel along a ray
    return np.unique(k)


def _walk_rays(origin, dirs, n, step_m, inv_voxel):  # typed in the docstring (numba infers)
    """The compiled walk: origin (3,), dirs (R, 3) float64, n (R,) int64 as
    :func:`traverse`'s, inv_voxel = 1 / voxel size [1/m]. Returns the (M, 3) int64
    voxel indices of the samples and whether they are distinct and in lexicographic
    (= key) order; if not, only repeats of the previous sample's voxel are dropped
    and the caller sorts."""
    total = 0
    for r in range(n.size):
        total += n[r]
    ijk = np.empty((total, 3), np.int64)
    o0, o1, o2 = origin[0], origin[1], origin[2]
    lo0 = lo1 = lo2 = 1 << 62  # voxel indices are within ±2²⁰ (voxel_keys)
    hi0 = hi1 = hi2 = -(1 << 62)
    m = 0
    for r in range(n.size):
        d0, d1, d2 = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        for j in range(n[r]):
            t = j * step_m
            i0 = math.floor((o0 + d0 * t) * inv_voxel)
            i1 = math.floor((o1 + d1 * t) * inv_voxel)
            i2 = math.floor((o2 + d2 * t) * inv_voxel)
            if m > 0 and i0 == ijk[m - 1, 0] and i1 == ijk[m - 1, 1] and i2 == ijk[m - 1, 2]:
                continue
            ijk[m, 0], ijk[m, 1], ijk[m, 2] = i0, i1, i2
            lo0, lo1, lo2 = min(lo0, i0), min(lo1, i1), min(lo2, i2)
            hi0, hi1, hi2 = max(hi0, i0), max(hi1, i1), max(hi2, i2)
            m += 1
    if m == 0:
        return ijk[:0], True
    s0, s1, s2 = hi0 - lo0 + 1, hi1 - lo1 + 1, hi2 - lo2 + 1
    if float(s0) * float(s1) * float(s2) > BITMAP_CELLS_PER_SAMPLE * m + 65536.0:
        return ijk[:m], False
    seen = np.zeros(s0 * s1 * s2, np.bool_)
    count = 0
    for q in range(m):
        cell = ((ijk[q, 0] - lo0) * s1 + (ijk[q, 1] - lo1)) * s2 + (ijk[q, 2] - lo2)
        if not seen[cell]:
            seen[cell] = True
            count += 1
    out = np.empty((count, 3), np.int64)
    q = 0
    for cell in range(seen.size):  # raster order: i slowest, k fastest = key order
        if seen[cell]:
            out[q, 0] = lo0 + cell // (s1 * s2)
            out[q, 1] = lo1 + (cell // s2) % s1
            out[q, 2] = lo2 + cell % s2
            q += 1
    return out, True


_walk = None if numba is None else numba.njit(cache=True, nogil=True)(_walk_rays)
