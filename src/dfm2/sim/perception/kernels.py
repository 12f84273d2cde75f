"""Compiled (numba) loops of the simulated perception model's per-view errors.

What NumPy could only write as many small array operations or several full-image
passes per frame: the per-object statistics (one pass over the instance-id image:
mean depth, centroid, pixel extent), the share of each box's projected outline in
view, the miss and confusion probabilities, the mask jitter (blanking the missed
objects and eroding/dilating each seen one, in order) and the Gaussian blur of the
cell grid. Each gives the numbers of its NumPy/SciPy formulation: the same sums in
the same order (``np.bincount``'s pixel order, ``scipy.ndimage``'s symmetric
correlation), the same 4-connected morphology; the probabilities and outlines agree
to within floating-point rounding. ``tests/sim/perception/test_sim_perception_kernels.py``
checks each against its reference.

numba comes with the ``sim`` extra. Kernels are compiled on first use and cached on
disk (``cache=True``): the first process of an installation pays ≈ 13 s, later ones
load the cache in well under a second.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.integer]
FloatArray = NDArray[np.floating]


@numba.njit(cache=True, nogil=True)
def id_stats(
    inv: IntArray, depth_m: FloatArray, counts: IntArray, K: FloatArray
) -> tuple[FloatArray, FloatArray, IntArray]:
    """Per id of a view, in one pass over the pixels.

    inv: (H, W) int64 index of each pixel's id (``LabelIndex.inv``); depth_m: (H, W)
    float depth [m] (non-finite or ≤ 0: no return); counts: (U,) pixels per id;
    K: (3, 3) intrinsics.
    Returns mean_depth (U,) float64 [m] over the pixels with a return (summed in
    pixel order, as ``np.bincount`` sums; none: +inf), off_axis (U,) angle [rad] of
    the pixel centroid off the optical axis, extents (U, 4) int64 ``row0, row1, col0,
    col1`` (half-open; ids without pixels: 0, 0, 0, 0).
    """
    H, W = inv.shape
    n_ids = counts.shape[0]
    n_ok = np.zeros(n_ids, np.float64)
    depth_sum = np.zeros(n_ids, np.float64)
    row_sum = np.zeros(n_ids, np.int64)
    col_sum = np.zeros(n_ids, np.int64)
    row0 = np.full(n_ids, -1, np.int64)
    row1 = np.zeros(n_ids, np.int64)
    col0 = np.full(n_ids, W, np.int64)
    col1 = np.zeros(n_ids, np.int64)
    for r in range(H):
        c = 0
        while c < W:  # one run of equal ids at a time, its sums kept in registers
            k = inv[r, c]
            ok, dsum = n_ok[k], depth_sum[k]
            start = c
            while c < W and inv[r, c] == k:
                d = np.float64(depth_m[r, c])
                if d > 0.0 and d < np.inf:
                    ok += 1.0
                    dsum += d
                c += 1
            n_ok[k], depth_sum[k] = ok, dsum
            row_sum[k] += r * (c - start)
            col_sum[k] += (start + c - 1) * (c - start) // 2
            if row0[k] < 0:
                row0[k] = r
            row1[k] = r + 1  # rows come in order: the last one seen is the largest
            col0[k] = min(col0[k], start)
            col1[k] = max(col1[k], c)
    mean_depth = np.full(n_ids, np.inf)
    off_axis = np.zeros(n_ids)
    ext = np.zeros((n_ids, 4), np.int64)
    for k in range(n_ids):
        if n_ok[k] > 0:
            mean_depth[k] = depth_sum[k] / n_ok[k]
        if row0[k] >= 0:
            ext[k, 0], ext[k, 1], ext[k, 2], ext[k, 3] = row0[k], row1[k], col0[k], col1[k]
            x = (col_sum[k] / counts[k] - K[0, 2]) / K[0, 0]
            y = (row_sum[k] / counts[k] - K[1, 2]) / K[1, 1]
            off_axis[k] = np.arctan(np.hypot(x, y))
    return mean_depth, off_axis, ext


@numba.njit(cache=True, nogil=True)
def cell_counts(inv: IntArray, stride: int, n_ids: int) -> IntArray:
    """(h·w, n_ids) int64: how many pixels of each index of ``inv`` (H, W) fall in each
    ``stride``-px cell (row-major cells, h = ⌈H/stride⌉, w = ⌈W/stride⌉); the counts of
    ``np.bincount(cell · n_ids + inv)``, without its two image-sized temporaries."""
    H, W = inv.shape
    w = (W + stride - 1) // stride
    out = np.zeros((((H + stride - 1) // stride) * w, n_ids), np.int64)
    for r in range(H):
        base = (r // stride) * w
        for c in range(W):
            out[base + c // stride, inv[r, c]] += 1
    return out


@numba.njit(cache=True, nogil=True)
def index_boxes(inv: IntArray, n_ids: int) -> IntArray:
    """(n_ids, 4) int64 ``row0, row1, col0, col1`` (half-open) of the pixels of each
    index of ``inv`` (H, W) (an index without pixels: 0, 0, 0, 0), in one pass."""
    H, W = inv.shape
    box = np.zeros((n_ids, 4), np.int64)
    box[:, 0], box[:, 2] = H, W
    for r in range(H):
        for c in range(W):
            k = inv[r, c]
            box[k, 0] = min(box[k, 0], r)
            box[k, 1] = r + 1  # rows come in order
            box[k, 2] = min(box[k, 2], c)
            box[k, 3] = max(box[k, 3], c + 1)
    for k in range(n_ids):
        if box[k, 1] == 0:
            box[k, 0] = box[k, 2] = 0
    return box


@numba.njit(cache=True, nogil=True)
def visible_fractions(
    ids: IntArray,
    counts: IntArray,
    corners: FloatArray,
    T_world_cam: FloatArray,
    K: FloatArray,
    H: int,
    W: int,
) -> FloatArray:
    """(U,) share of each box id's projected outline that its pixels cover.

    ids, counts: (U,) a view's ids and their pixel counts; corners: (B, 8, 3) world
    corners [m] of the boxes (box b is id b + 2); T_world_cam: (4, 4) camera pose
    (camera RDF); K: (3, 3); H, W: image size. The outline is the image rectangle
    bounding the box's projected corners (depth clamped to ≥ 0.05 m), clipped to the
    image. Ids that are not boxes, and boxes whose outline has no area: 1.
    """
    out = np.ones(ids.shape[0])
    for k in range(ids.shape[0]):
        b = ids[k] - 2
        if b < 0 or b >= corners.shape[0]:
            continue
        u0, u1, v0, v1 = np.inf, -np.inf, np.inf, -np.inf
        for j in range(8):
            d0 = corners[b, j, 0] - T_world_cam[0, 3]
            d1 = corners[b, j, 1] - T_world_cam[1, 3]
            d2 = corners[b, j, 2] - T_world_cam[2, 3]
            x = d0 * T_world_cam[0, 0] + d1 * T_world_cam[1, 0] + d2 * T_world_cam[2, 0]
            y = d0 * T_world_cam[0, 1] + d1 * T_world_cam[1, 1] + d2 * T_world_cam[2, 1]
            z = d0 * T_world_cam[0, 2] + d1 * T_world_cam[1, 2] + d2 * T_world_cam[2, 2]
            z = max(z, 0.05)
            u = K[0, 0] * x / z + K[0, 2]
            v = K[1, 1] * y / z + K[1, 2]
            u0, u1, v0, v1 = min(u0, u), max(u1, u), min(v0, v), max(v1, v)
        du = min(max(u1, 0.0), W) - min(max(u0, 0.0), W)
        dv = min(max(v1, 0.0), H) - min(max(v0, 0.0), H)
        area = du * dv
        if area > 0:
            out[k] = min(1.0, counts[k] / area)
    return out


@numba.njit(cache=True, nogil=True)
def detection_probabilities(
    depth_m: FloatArray,
    counts: IntArray,
    visible: FloatArray,
    detect_max: float,
    half_range_m: float,
    area_px: float,
    occlusion_power: float,
) -> FloatArray:
    """(U,) ``detect_max / (1 + (d / half_range)²) · (1 − exp(−pixels / area)) ·
    visible^power`` (a factor whose parameter is ≤ 0 is left out; NaN: 0)."""
    p = np.empty(depth_m.shape[0])
    for k in range(p.shape[0]):
        q = detect_max
        if half_range_m > 0:
            q /= 1.0 + (depth_m[k] / half_range_m) ** 2
        if area_px > 0:
            q *= 1.0 - np.exp(-counts[k] / area_px)
        if occlusion_power > 0:
            q *= visible[k] ** occlusion_power
        p[k] = 0.0 if np.isnan(q) else q
    return p


@numba.njit(cache=True, nogil=True)
def confusion_probabilities(
    depth_m: FloatArray,
    off_axis_rad: FloatArray,
    half_fov_rad: float,
    base: float,
    far: float,
    oblique: float,
    range_m: float,
) -> FloatArray:
    """(U,) ``base + far · min(d / range, 1) + oblique · min(angle / half_fov, 1)``,
    clipped to [0, 1] (no return, d = +inf, counts as far)."""
    p = np.empty(depth_m.shape[0])
    for k in range(p.shape[0]):
        f = min(max(depth_m[k] / range_m, 0.0), 1.0)
        o = min(max(off_axis_rad[k] / half_fov_rad, 0.0), 1.0)
        p[k] = min(max(base + far * f + oblique * o, 0.0), 1.0)
    return p


@numba.njit(cache=True, nogil=True)
def _grow(src, dst, shrink):
    """dst = one 4-connected dilation (``shrink`` False; border 0) or erosion (True;
    border 1) step of a (h, w) uint8 0/1 mask. A missing neighbour at the border is
    replaced by the pixel itself, which is the same as 0 for "or" and 1 for "and";
    the interior loops have no branches, so the compiler vectorises them."""
    h, w = src.shape
    for r in range(h):
        o, m = dst[r], src[r]
        up = src[r - 1] if r > 0 else m
        dn = src[r + 1] if r < h - 1 else m
        if w == 1:
            o[0] = (m[0] & up[0] & dn[0]) if shrink else (m[0] | up[0] | dn[0])
        elif shrink:
            o[0] = m[0] & up[0] & dn[0] & m[1]
            for c in range(1, w - 1):
                o[c] = m[c] & up[c] & dn[c] & m[c - 1] & m[c + 1]
            o[w - 1] = m[w - 1] & up[w - 1] & dn[w - 1] & m[w - 2]
        else:
            o[0] = m[0] | up[0] | dn[0] | m[1]
            for c in range(1, w - 1):
                o[c] = m[c] | up[c] | dn[c] | m[c - 1] | m[c + 1]
            o[w - 1] = m[w - 1] | up[w - 1] | dn[w - 1] | m[w - 2]


@numba.njit(cache=True, nogil=True)
def jitter_labels(
    labels: IntArray,
    inv: IntArray,
    ids: IntArray,
    seen: NDArray[np.bool_],
    order: IntArray,
    radii: IntArray,
    extents: IntArray,
    keep_id: int,
    zero_index: int,
) -> tuple[IntArray, IntArray]:
    """An (H, W) instance-id image with missed ids blanked and masks eroded/dilated.

    labels, inv: the image and the index of each pixel's id in ``ids`` (U,); seen:
    (U,) bool, False blanks the id's pixels to 0 (nothing); order: (U,) the order in
    which the ids are jittered; radii: (U,) int64 radius [px] of each (> 0 dilate,
    < 0 erode by at most a quarter of the object's smaller side); extents: (U, 4)
    int64 ``row0, row1, col0, col1`` of each id's pixels in ``labels``. Id 0 and
    missed ids are not jittered. A dilation grows the object over every id but
    ``keep_id`` (the floor); an erosion sets the removed ring to 0. Each object works
    on the image as the objects before it left it, within its extent grown by its
    radius. Returns the new image and ``inv``, updated in place to the index of each
    of its pixels (``zero_index`` for 0).
    """
    H, W = labels.shape
    out, out_inv = labels.copy(), inv  # the index is updated in place
    for k in range(ids.shape[0]):  # blank the missed objects, within their extents
        if seen[k] or ids[k] == 0:
            continue
        for r in range(extents[k, 0], extents[k, 1]):
            for c in range(extents[k, 2], extents[k, 3]):
                if inv[r, c] == k:
                    out[r, c] = 0
                    out_inv[r, c] = zero_index
    # the mask and two grow buffers, each below malloc's mmap threshold (one block of
    # all three was above it: fresh pages, and their faults, every frame)
    scratch = [np.empty(H * W, np.uint8) for _ in range(3)]
    for k in order:
        i, rad = ids[k], radii[k]
        if i == 0 or not seen[k]:
            continue
        if rad < 0:
            rad = -min(-rad, min(extents[k, 1] - extents[k, 0], extents[k, 3] - extents[k, 2]) // 4)
        if rad == 0:
            continue
        a = abs(rad)
        r0, c0 = max(extents[k, 0] - a, 0), max(extents[k, 2] - a, 0)
        r1, c1 = min(extents[k, 1] + a, H), min(extents[k, 3] + a, W)
        h, w = r1 - r0, c1 - c0
        mask = scratch[0][: h * w].reshape(h, w)
        for y in range(h):
            row, m = out[r0 + y, c0:c1], mask[y]
            for x in range(w):
                m[x] = row[x] == i
        src, dst = mask, scratch[1][: h * w].reshape(h, w)
        for step in range(a):
            _grow(src, dst, rad < 0)
            src, dst = dst, scratch[1 + (step + 1) % 2][: h * w].reshape(h, w)
        grown = src
        for y in range(h):  # only the ring where the grown mask differs is written
            row, row_inv, g, m = out[r0 + y, c0:c1], out_inv[r0 + y, c0:c1], grown[y], mask[y]
            for x in range(w):
                if g[x] != m[x]:
                    if rad < 0:  # eroded away
                        row[x], row_inv[x] = 0, zero_index
                    elif row[x] != keep_id:  # grown into
                        row[x], row_inv[x] = i, k
    return out, out_inv


@numba.njit(cache=True, nogil=True)
def _reflect(j, n):
    """Index ``j`` of a length-``n`` axis extended by reflection (… c b a | a b c …)."""
    period = 2 * n
    j %= period
    return period - 1 - j if j >= n else j


@numba.njit(cache=True, nogil=True)
def _blur_rows(src, dst, taps):
    """dst[i] = Σ taps · src[rows around i] of an (n, m) float32 array, along axis 0,
    reflected at the ends; each output summed in float64 as
    ``scipy.ndimage.correlate1d`` sums a symmetric kernel (centre tap, then the
    outermost pair inwards), then rounded to float32."""
    n, m = src.shape
    r = (taps.shape[0] - 1) // 2
    acc = np.empty(m, np.float64)
    for i in range(n):
        t, x = taps[r], src[i]
        for c in range(m):
            acc[c] = np.float64(x[c]) * t
        for jj in range(-r, 0):
            lo, hi, t = src[_reflect(i + jj, n)], src[_reflect(i - jj, n)], taps[r + jj]
            for c in range(m):
                acc[c] += (np.float64(lo[c]) + np.float64(hi[c])) * t
        out = dst[i]
        for c in range(m):
            out[c] = acc[c]


@numba.njit(cache=True, nogil=True)
def blur_grid(grid: NDArray[np.float32], taps: FloatArray) -> NDArray[np.float32]:
    """A (h, w, C) float32 grid correlated with symmetric ``taps`` along rows, then
    columns (``ndimage.gaussian_filter(grid, (σ, σ, 0))`` given its taps)."""
    h, w, C = grid.shape
    rows = np.empty((h, w * C), np.float32)
    _blur_rows(grid.reshape(h, w * C), rows, taps)
    out = np.empty((h, w, C), np.float32)
    rows3 = rows.reshape(h, w, C)
    for i in range(h):  # along columns: each image row is a (w, C) array
        _blur_rows(rows3[i], out[i], taps)
    return out
