"""Depth back-projection: hotspot pixels → world points (paper §IV-A).

"These pixels are projected, voxelized and integrated into the voxel map": this
module does the *projected* step. A pixel (r, c) with depth z along the optical
axis maps to the camera-frame point (OpenCV RDF: x right, y down, z forward)

    p_cam = z · K⁻¹ [c, r, 1]ᵀ

(pixel centres at integer coordinates, so ``c = u`` and ``r = v``) and to the world
point (ENU) ``p_world = R p_cam + t`` with ``[R | t] = T_world_cam[:3]``. All of it
is one (N, 3) @ (3, 3) product; only the pixels that pass the mask, the stride and
the depth check are touched.

:func:`patch_index` / :func:`features_at_pixels` look up the dense feature cell
(``pixel // stride_px``, clipped) each back-projected pixel came from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import check_rigid_transform
from dfm2.monitor.buffer import Frame
from dfm2.perception.base import DenseFeatures

ROTATION_ATOL = 1e-4


@dataclass(frozen=True)
class BackProjection:
    """Back-projected pixels.

    points_world: (N, 3) float64 world points (ENU) [m].
    pixel_rc: (N, 2) int64 (row, col) of each point's pixel in the full image,
        in row-major order.
    depth_m: (N,) float64 depth along the optical axis of each point [m].
    """

    points_world: NDArray[np.float64]
    pixel_rc: NDArray[np.int64]
    depth_m: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.points_world.shape[0])


def _finite_matrix(value: ArrayLike, shape: tuple[int, int], what: str, name: str) -> NDArray:
    """``value`` as a finite float64 array of ``shape`` (numeric input only)."""
    arr = np.asarray(value)
    if arr.shape != shape or not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name}: expected {shape} numeric {what}, got {arr.shape} {arr.dtype}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values")
    return arr


def check_intrinsics(K: ArrayLike, name: str = "K") -> NDArray[np.float64]:
    """(3, 3) finite float64 pinhole intrinsics with fx, fy > 0 and last row [0, 0, 1]."""
    arr = _finite_matrix(K, (3, 3), "intrinsics", name)
    if arr[0, 0] <= 0 or arr[1, 1] <= 0 or not np.array_equal(arr[2], [0.0, 0.0, 1.0]):
        raise ValueError(f"{name}: needs fx, fy > 0 and last row [0, 0, 1], got {arr.tolist()}")
    return arr


def check_pose(T: ArrayLike, name: str = "T_world_cam") -> NDArray[np.float64]:
    """(4, 4) finite float64 rigid transform (orthonormal rotation, det +1, last row
    [0, 0, 0, 1], tolerance ``ROTATION_ATOL``)."""
    arr = _finite_matrix(T, (4, 4), "pose", name)
    check_rigid_transform(arr, name, ROTATION_ATOL)
    return arr


def _check_stride(pixel_stride: int) -> int:
    if isinstance(pixel_stride, bool) or not isinstance(pixel_stride, int | np.integer):
        raise ValueError(f"pixel_stride: must be an int >= 1, got {pixel_stride!r}")
    if pixel_stride < 1:
        raise ValueError(f"pixel_stride: must be an int >= 1, got {pixel_stride!r}")
    return int(pixel_stride)


def _in_range(depth: NDArray[np.floating], max_range: float) -> NDArray[np.bool_]:
    """Depths with a return: > 0, ≤ ``max_range`` and finite."""
    valid = (depth > 0) & (depth <= max_range)
    if np.isinf(max_range):
        valid &= depth < np.inf
    return valid


def backproject(
    depth_m: ArrayLike,
    K: ArrayLike,
    T_world_cam: ArrayLike,
    mask: ArrayLike | None = None,
    max_range_m: float = 20.0,
    pixel_stride: int = 1,
) -> BackProjection:
    """World points of the valid (and masked) pixels of a depth image.

    Parameters
    ----------
    depth_m: (H, W) float depth along the optical axis [m]. 0, negative, NaN, +inf
        and depths above ``max_range_m`` are dropped.
    K: (3, 3) intrinsics [px], pixel centres at integer coordinates.
    T_world_cam: (4, 4) camera-to-world pose (camera OpenCV RDF, world ENU) [m].
    mask: optional (H, W) bool; only True pixels are back-projected.
    max_range_m: largest depth kept [m] (> 0; ``inf`` keeps every finite depth).
    pixel_stride: keep every ``pixel_stride``-th row and column (rows/cols
        0, s, 2s, …) — a cheap way to thin dense masks.

    Returns
    -------
    :class:`BackProjection` with N ≤ H·W / pixel_stride² points in row-major pixel order.
    Raises ``ValueError`` naming the bad argument (``depth_m``, ``K``,
    ``T_world_cam``, ``mask``, ``max_range_m``, ``pixel_stride``).
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating) or depth.size == 0:
        raise ValueError(
            f"depth_m: expected non-empty (H, W) float, got {depth.shape} {depth.dtype}"
        )
    Kf = check_intrinsics(K, "K")
    T = check_pose(T_world_cam, "T_world_cam")
    max_range = float(max_range_m)
    if not max_range > 0:  # NaN fails too
        raise ValueError(f"max_range_m: must be > 0, got {max_range_m!r}")
    stride = _check_stride(pixel_stride)
    sub = depth[::stride, ::stride]
    if mask is None:
        r_sub, c_sub = np.nonzero(_in_range(sub, max_range))
    else:  # the masked pixels first (a detection's mask is a small part of the image)
        m = np.asarray(mask)
        if m.dtype != np.bool_ or m.shape != depth.shape:
            raise ValueError(f"mask: expected {depth.shape} bool, got {m.shape} {m.dtype}")
        r_sub, c_sub = np.nonzero(m[::stride, ::stride])
        keep = _in_range(sub[r_sub, c_sub], max_range)
        r_sub, c_sub = r_sub[keep], c_sub[keep]
    z = sub[r_sub, c_sub].astype(np.float64)
    rows = r_sub.astype(np.int64) * stride
    cols = c_sub.astype(np.int64) * stride
    # p_world = R K⁻¹ [u z, v z, z] + t, as one product with M = R K⁻¹.
    M = T[:3, :3] @ np.linalg.inv(Kf)
    uvz = np.stack([cols * z, rows * z, z], axis=1)
    points = uvz @ M.T + T[:3, 3]
    return BackProjection(points_world=points, pixel_rc=np.stack([rows, cols], axis=1), depth_m=z)


def backproject_frame(
    frame: Frame,
    mask: ArrayLike | None = None,
    max_range_m: float = 20.0,
    pixel_stride: int = 1,
) -> BackProjection:
    """:func:`backproject` of a :class:`~dfm2.monitor.buffer.Frame`'s depth, K and pose."""
    return backproject(frame.depth_m, frame.K, frame.T_world_cam, mask, max_range_m, pixel_stride)


def _cell(coord: NDArray[np.int64], n_img: int, n_cells: int, stride: int) -> NDArray[np.int64]:
    """Feature-cell index along one axis, the rule of ``hotspots.hotspot_search``."""
    if n_cells == -(-n_img // stride):  # the grid tiles the image at ``stride`` px
        idx = coord // stride
    else:  # cells span the image evenly (an encoder that resized the image)
        idx = np.floor((coord + 0.5) * (n_cells / n_img)).astype(np.int64)
    return np.clip(idx, 0, n_cells - 1)


def patch_index(features: DenseFeatures, pixel_rc: ArrayLike) -> NDArray[np.int64]:
    """(N,) flat index into ``features.features.reshape(h * w, D)`` of each pixel's cell.

    The cell of pixel (r, c) is (r // stride_px, c // stride_px) when the (h, w)
    grid tiles the image at ``stride_px`` (h = ceil(H / stride_px), partial last
    cells allowed); otherwise cells span the image evenly — the same rule
    :func:`dfm2.perception.hotspots.hotspot_search` upsamples its masks with, so a
    hot pixel reads the cell that made it hot. ``pixel_rc`` is (N, 2) integer
    (row, col) inside ``features.image_shape``; else ``ValueError``.
    """
    f = np.asarray(features.features)
    if f.ndim != 3:
        raise ValueError(f"features: expected (h, w, D) features, got shape {f.shape}")
    stride = int(features.stride_px)
    if stride < 1:
        raise ValueError(f"features: stride_px must be >= 1, got {features.stride_px!r}")
    rc = np.asarray(pixel_rc)
    if (
        rc.ndim != 2
        or rc.shape[1] != 2
        or not (np.issubdtype(rc.dtype, np.integer) or rc.size == 0)
    ):
        raise ValueError(f"pixel_rc: expected (N, 2) integer, got {rc.shape} {rc.dtype}")
    rc = rc.astype(np.int64, copy=False)
    H, W = (int(s) for s in features.image_shape)
    if rc.size and (rc.min() < 0 or rc[:, 0].max() >= H or rc[:, 1].max() >= W):
        raise ValueError(f"pixel_rc: pixels must lie inside image_shape {(H, W)}")
    h, w = f.shape[:2]
    return _cell(rc[:, 0], H, h, stride) * w + _cell(rc[:, 1], W, w, stride)


def features_at_pixels(features: DenseFeatures, pixel_rc: ArrayLike) -> NDArray[np.float32]:
    """(N, D) feature of the patch each (row, col) pixel falls in (see :func:`patch_index`).

    Copies N·D values; for many pixels per patch, pass ``patch_index`` and the
    (h·w, D) table to :meth:`dfm2.mapping.SemanticVoxelMap.integrate` instead.
    """
    idx = patch_index(features, pixel_rc)
    f = np.asarray(features.features)
    return f.reshape(-1, f.shape[2])[idx]
