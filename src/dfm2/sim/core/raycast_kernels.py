"""Compiled (numba) pixel loops of the ray-casting camera (:mod:`dfm2.sim.core.raycast`).

``cast_boxes`` finds every pixel's nearest box hit (slab test in the box's frame)
over the boxes inside the view frustum, nearest first, each only between the edges
of its near-clipped projected outline (``outline``, ``convex_hull``, ``row_span``);
``compose`` turns the hits and the floor into colour, instance ids and depth.
Compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
TIE = 1e-5  # hits this close (relative depth) are a tie, won by the box drawn first


_EDGES = np.array([(a, a | bit) for a in range(8) for bit in (1, 2, 4) if not a & bit])
MAX_OUTLINE = 14  # 8 corners + at most 6 points where the near plane cuts the edges


@numba.njit(cache=True, nogil=True)
def outline(
    b: int,
    geometry: FloatArray,
    pose: FloatArray,
    lens: FloatArray,
    H: int,
    W: int,
    hull: FloatArray,
) -> tuple[int, float, bool]:
    """Projected outline of box ``b``, clipped at the near plane (arguments as
    :func:`cast_boxes`'s; H, W: the frame's size [px]).

    Writes the outline's convex hull (pixel u, v per vertex, in order) to ``hull``
    (MAX_OUTLINE, 2) and returns its number of vertices, the least camera-frame z of
    the box's corners [m] (no point of the box is nearer along the optical axis), and
    whether the box lies wholly outside one plane of the view frustum (near, far, the
    four sides through the outermost pixel centres)."""
    c, s = geometry[b, 6], geometry[b, 7]
    fx, fy, cx, cy, near, far = lens[0], lens[1], lens[2], lens[3], lens[4], lens[5]
    tx, ty = cx / fx, (H - cy) / fy  # |x/z|, |y/z| of the outermost pixel centres (≥)
    cam = np.empty((8, 3))
    left = right = top = bottom = True  # every corner outside that side so far
    for k in range(8):  # corner k has signs (k >> 2, k >> 1, k) & 1 along x, y, z
        lx = geometry[b, 3] * (1.0 if k & 4 else -1.0)
        ly = geometry[b, 4] * (1.0 if k & 2 else -1.0)
        wx = geometry[b, 0] + c * lx - s * ly - pose[0, 3]
        wy = geometry[b, 1] + s * lx + c * ly - pose[1, 3]
        wz = geometry[b, 2] + geometry[b, 5] * (1.0 if k & 1 else -1.0) - pose[2, 3]
        for j in range(3):
            cam[k, j] = pose[0, j] * wx + pose[1, j] * wy + pose[2, j] * wz
        xc, yc, zc = cam[k, 0], cam[k, 1], cam[k, 2]
        left &= xc < -tx * zc
        right &= xc > tx * zc
        top &= yc < -ty * zc
        bottom &= yc > ty * zc
    z_min, z_max = cam[:, 2].min(), cam[:, 2].max()
    if z_max < near or z_min > far or left or right or top or bottom:
        return 0, z_min, True
    pts = np.empty((MAX_OUTLINE, 2))
    m = 0
    for k in range(8):
        if cam[k, 2] >= near:
            pts[m, 0] = fx * cam[k, 0] / cam[k, 2] + cx
            pts[m, 1] = fy * cam[k, 1] / cam[k, 2] + cy
            m += 1
    for e in range(12):  # where an edge crosses the near plane
        i, j = _EDGES[e, 0], _EDGES[e, 1]
        zi, zj = cam[i, 2], cam[j, 2]
        if (zi < near) != (zj < near):
            f = (near - zi) / (zj - zi)
            pts[m, 0] = fx * (cam[i, 0] + f * (cam[j, 0] - cam[i, 0])) / near + cx
            pts[m, 1] = fy * (cam[i, 1] + f * (cam[j, 1] - cam[i, 1])) / near + cy
            m += 1
    return convex_hull(pts[:m], hull), z_min, False


@numba.njit(cache=True, nogil=True)
def convex_hull(pts: FloatArray, hull: FloatArray) -> int:
    """Convex hull of points (m, 2) (monotone chain), written to ``hull`` in
    counter-clockwise order; returns its number of vertices."""
    order = np.argsort(pts[:, 0] + 1e-9 * pts[:, 1])
    m = len(order)
    if m < 3:
        for i in range(m):
            hull[i] = pts[order[i]]
        return m
    chain = np.empty((2 * m, 2))
    n = 0
    for sweep in range(2):  # lower hull left to right, then upper right to left
        start = n
        for r in range(m):
            p = pts[order[r] if sweep == 0 else order[m - 1 - r]]
            while n - start >= 2:
                o, a = chain[n - 2], chain[n - 1]
                if (a[0] - o[0]) * (p[1] - o[1]) - (a[1] - o[1]) * (p[0] - o[0]) > 0.0:
                    break
                n -= 1
            chain[n] = p
            n += 1
        n -= 1  # the last point starts the other chain
    for i in range(n):
        hull[i] = chain[i]
    return n


@numba.njit(cache=True, nogil=True)
def row_span(hull: FloatArray, m: int, v: int, W: int) -> tuple[int, int]:
    """Columns (lo, hi) of pixel row ``v`` inside the outline ``hull[:m]``, widened by a
    pixel on each side and clipped to the image; lo > hi if the row misses it."""
    lo, hi = np.inf, -np.inf
    for e in range(m):
        ua, va = hull[e, 0], hull[e, 1]
        ub, vb = hull[(e + 1) % m, 0], hull[(e + 1) % m, 1]
        if va > vb:
            ua, va, ub, vb = ub, vb, ua, va
        if v < va - 1.0 or v > vb + 1.0:
            continue
        if vb - va < 1e-9:
            lo, hi = min(lo, ua, ub), max(hi, ua, ub)
            continue
        f = min(max((v - va) / (vb - va), 0.0), 1.0)
        u = ua + f * (ub - ua)
        lo, hi = min(lo, u), max(hi, u)
    if lo > hi:
        return 0, -1
    return max(0, int(np.floor(lo)) - 1), min(W - 1, int(np.ceil(hi)) + 1)


@numba.njit(cache=True, nogil=True, error_model="numpy")  # 1/0 = inf, as IEEE says
def cast_boxes(
    rank: NDArray[np.int64],
    geometry: FloatArray,
    pose: FloatArray,
    lens: FloatArray,
    depth: FloatArray,
    box: NDArray[np.int64],
    face: NDArray[np.int64],
) -> None:
    """Nearest hit of every pixel's ray among all boxes, written in place: depth (H, W)
    [m along the optical axis], box index (−1: none), face 0–5 (−x, +x, −y, +y, −z,
    +z of the box frame). On equal depth (within ``TIE``) the box of lower
    ``rank`` (drawn first) wins. A box outside the view frustum is skipped; the
    others are tested, nearest first, on the pixels of their projected outline
    where nothing already hit is nearer than all of the box.

    geometry: (B, 8) per box its centre x, y, z [m, world], half extents x, y, z [m,
    box frame] and cos, sin of its yaw. pose: (3, 4) camera-to-world [R | eye]
    (OpenCV RDF camera). lens: (6,) fx, fy, cx, cy [px], near, far [m]."""
    H, W = depth.shape
    fx, fy, cx, cy, near, far = lens[0], lens[1], lens[2], lens[3], lens[4], lens[5]
    R = pose[:, :3]
    n_boxes = len(geometry)
    boxes = np.empty(n_boxes, np.int64)
    z_min = np.empty(n_boxes)
    hulls = np.empty((n_boxes, MAX_OUTLINE, 2))
    hull_size = np.empty(n_boxes, np.int64)
    n = 0
    for b in range(n_boxes):
        m, z, culled = outline(b, geometry, pose, lens, H, W, hulls[n])
        if not culled:
            boxes[n], z_min[n], hull_size[n] = b, z, m
            n += 1
    for i in np.argsort(z_min[:n]):
        b, zb, hull, m = boxes[i], z_min[i], hulls[i], hull_size[i]
        v0 = max(0, int(np.floor(hull[:m, 1].min())) - 1)
        v1 = min(H - 1, int(np.ceil(hull[:m, 1].max())) + 1)
        c, s = geometry[b, 6], geometry[b, 7]
        hx, hy, hz = geometry[b, 3], geometry[b, 4], geometry[b, 5]
        ex, ey, ez = (
            pose[0, 3] - geometry[b, 0],
            pose[1, 3] - geometry[b, 1],
            pose[2, 3] - geometry[b, 2],
        )
        ox, oy, oz = c * ex + s * ey, -s * ex + c * ey, ez  # camera origin, box frame
        # ray direction in the box frame is affine in (xn, yn): d = A·xn + B·yn + Q
        ax, ay, az = c * R[0, 0] + s * R[1, 0], -s * R[0, 0] + c * R[1, 0], R[2, 0]
        bx, by, bz = c * R[0, 1] + s * R[1, 1], -s * R[0, 1] + c * R[1, 1], R[2, 1]
        qx, qy, qz = c * R[0, 2] + s * R[1, 2], -s * R[0, 2] + c * R[1, 2], R[2, 2]
        for v in range(v0, v1 + 1):
            yn = (v - cy) / fy
            rx, ry, rz = bx * yn + qx, by * yn + qy, bz * yn + qz  # row-constant part
            lo, hi = row_span(hull, m, v, W)
            for u in range(lo, hi + 1):
                d_now = depth[v, u]
                if d_now < zb:  # something nearer than all of this box
                    continue
                xn = (u - cx) / fx
                # slab test; 1/0 = ±inf makes a ray parallel to a slab miss or span it
                ix, iy, iz = 1.0 / (ax * xn + rx), 1.0 / (ay * xn + ry), 1.0 / (az * xn + rz)
                x1, x2 = (-hx - ox) * ix, (hx - ox) * ix
                y1, y2 = (-hy - oy) * iy, (hy - oy) * iy
                z1, z2 = (-hz - oz) * iz, (hz - oz) * iz
                t_in, t_out = min(x1, x2), max(x1, x2)
                t_in = max(t_in, min(y1, y2))
                t_out = min(t_out, max(y1, y2))
                t_in = max(t_in, min(z1, z2))
                t_out = min(t_out, max(z1, z2))
                if t_in > t_out or t_in < near or t_in > far:
                    continue
                if t_in >= d_now * (1.0 - TIE) and (
                    t_in > d_now * (1.0 + TIE) or rank[b] > rank[box[v, u]]
                ):
                    continue  # farther, or a tie lost to the box drawn first
                depth[v, u] = t_in
                box[v, u] = b
                # the face entered: that of the slab entered last
                if t_in == min(x1, x2):
                    face[v, u] = 0 if x1 < x2 else 1
                elif t_in == min(y1, y2):
                    face[v, u] = 2 if y1 < y2 else 3
                else:
                    face[v, u] = 4 if z1 < z2 else 5


@numba.njit(cache=True, nogil=True)
def compose(
    depth: FloatArray,
    box: NDArray[np.int64],
    face: NDArray[np.int64],
    t_floor: FloatArray,
    floor: bool,
    lens: FloatArray,
    face_rgb: NDArray[np.uint8],
    floor_rgb: NDArray[np.uint8],
    background_rgb: NDArray[np.uint8],
    rgb: NDArray[np.uint8],
    labels: NDArray[np.int32],
    depth32: NDArray[np.float32],
) -> None:
    """Colour, instance id and float32 depth of every pixel from its nearest box hit,
    with the floor drawn where it is nearer (an object on the floor wins the tie);
    ``lens`` as :func:`cast_boxes`'s (only near and far are read)."""
    H, W = depth.shape
    near, far = lens[4], lens[5]
    for v in range(H):
        for u in range(W):
            d, b = depth[v, u], box[v, u]
            if floor:
                t = t_floor[v, u]
                if t >= near and t <= far and t * (1.0 + 1e-5) < d:
                    depth32[v, u] = t
                    labels[v, u] = 1
                    for k in range(3):
                        rgb[v, u, k] = floor_rgb[k]
                    continue
            depth32[v, u] = d
            if b >= 0:
                labels[v, u] = b + 2
                for k in range(3):
                    rgb[v, u, k] = face_rgb[b, face[v, u], k]
            else:
                labels[v, u] = 0
                for k in range(3):
                    rgb[v, u, k] = background_rgb[k]
