"""The per-view errors of the simulated perception model, vectorised over objects.

:class:`~dfm2.sim.perception.model.SimulatedPerception` draws, per frame, which
objects are missed, which are confused, how each mask is eroded or dilated and how
features bleed between cells; this module holds the arithmetic behind those draws:
an instance-id image's index (:func:`label_index`), per-object statistics (mean
depth, angle off the optical axis, visible share of the projected box outline), the
miss and confusion probabilities, the mask jitter and the feature-grid blur. Every
function gives the features and masks of the model's first (per-object loop) version
exactly, so the same seed still gives the same perception (detection confidences
agree to ~1e-14); the pixel loops behind them are compiled
(:mod:`dfm2.sim.perception.kernels`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.perception.config import PerceptionModelConfig
from dfm2.sim.perception.kernels import (
    blur_grid,
    confusion_probabilities,
    detection_probabilities,
    id_stats,
    jitter_labels,
    visible_fractions,
)

_LUT_MAX_ID = 1 << 16  # ids up to this use a lookup table instead of a sorted search
_CORNER_SIGNS = np.array(
    [[a, b, e] for a in (-1, 1) for b in (-1, 1) for e in (-1, 1)], dtype=float
)  # (8, 3) corner offsets of a box, in units of its half sizes


@dataclass(frozen=True)
class LabelIndex:
    """The distinct ids of an instance-id image and where each pixel's id sits.

    ids: (U,) sorted distinct ids (the image's dtype); counts: (U,) int64 pixels per
    id; inv: (H, W) int64 index into ``ids`` of every pixel; lut: (max id + 1,) int64
    id → index table (None when the ids are negative or very large).
    """

    ids: NDArray[np.integer]
    counts: NDArray[np.int64]
    inv: NDArray[np.int64]
    lut: NDArray[np.int64] | None

    def index_of(self, image: NDArray[np.integer]) -> NDArray[np.int64]:
        """(H, W) ``np.searchsorted(ids, image)`` for an image of ids from ``ids`` or 0."""
        if self.lut is None:
            return np.searchsorted(self.ids, image)
        return self.lut[image]


def label_index(labels: NDArray[np.integer]) -> LabelIndex:
    """``np.unique(labels, return_counts=True)`` and ``searchsorted``, by counting."""
    flat = labels.ravel()
    lo = int(flat.min()) if flat.size else 0
    hi = int(flat.max()) if flat.size else 0
    if lo < 0 or hi > _LUT_MAX_ID:
        ids, counts = np.unique(labels, return_counts=True)
        return LabelIndex(ids, counts, np.searchsorted(ids, labels), None)
    per_id = np.bincount(flat, minlength=1)
    present = np.flatnonzero(per_id)
    lut = np.zeros(len(per_id), dtype=np.int64)  # id 0, if absent, maps to index 0 too
    lut[present] = np.arange(len(present))
    return LabelIndex(present.astype(labels.dtype), per_id[present], lut[labels], lut)


def box_corners(boxes: BoxSet) -> NDArray[np.float64]:
    """(B, 8, 3) world corners [m] of every (yawed) box."""
    if len(boxes) == 0:
        return np.zeros((0, 8, 3))
    R = np.zeros((len(boxes), 3, 3))
    for b, yaw in enumerate(boxes.yaws_rad.tolist()):
        c, s = math.cos(yaw), math.sin(yaw)
        R[b] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    half = _CORNER_SIGNS[None, :, :] * boxes.sizes_m[:, None, :] / 2.0
    return boxes.centers_m[:, None, :] + np.matmul(half, R.transpose(0, 2, 1))


@dataclass(frozen=True)
class ObjectStats:
    """Per id of a view: mean depth [m], angle off the optical axis [rad], the visible
    share of its projected box outline, its pixel extent (U, 4) ``row0, row1, col0,
    col1`` (half-open, as ``ndimage.find_objects`` gives it), and the camera's
    horizontal half field of view."""

    depth_m: NDArray[np.float64]
    off_axis_rad: NDArray[np.float64]
    visible_fraction: NDArray[np.float64]
    extents: NDArray[np.int64]
    half_fov_rad: float


def object_stats(
    index: LabelIndex,
    depth_m: NDArray[np.floating],
    K: NDArray[np.float64],
    T_world_cam: NDArray[np.float64] | None,
    corners: NDArray[np.float64],
) -> ObjectStats:
    """Statistics of every id of a view: ``depth_m`` (H, W) [m] (non-finite or ≤ 0:
    no return), intrinsics ``K`` (3, 3), the *true* camera pose (4, 4) (None: every
    object counts as unoccluded) and the world's box corners (B, 8, 3) (box b is id
    b + 2)."""
    ids, counts = index.ids, index.counts
    U = len(ids)
    H, W = index.inv.shape
    depth = np.asarray(depth_m)
    if depth.shape != (H, W):
        raise ValueError(f"depth_m: shape {depth.shape} differs from the labels' {(H, W)}")
    if depth.dtype not in (np.float32, np.float64):
        depth = depth.astype(np.float64)
    mean_depth, off_axis, extents = id_stats(index.inv, depth, counts, K)
    if T_world_cam is None:
        visible = np.ones(U)
    else:
        visible = visible_fractions(ids, counts, corners, T_world_cam, K, H, W)
    half_fov = math.atan(max(K[0, 2], W - K[0, 2]) / K[0, 0])
    return ObjectStats(mean_depth, off_axis, visible, extents, half_fov)


def detection_probability(
    cfg: PerceptionModelConfig, stats: ObjectStats, counts: NDArray[np.integer]
) -> NDArray[np.float64]:
    """(U,) probability that each id of a view is detected (not missed): ``detect_max``,
    halved at ``detect_half_range_m``, rising with pixel area (``detect_area_px``),
    falling with occlusion (visible share ^ ``occlusion_power``)."""
    factors = (cfg.detect_max, cfg.detect_half_range_m, cfg.detect_area_px, cfg.occlusion_power)
    pixels = np.asarray(counts, dtype=np.int64)
    return detection_probabilities(stats.depth_m, pixels, stats.visible_fraction, *factors)


def confusion_probability(cfg: PerceptionModelConfig, stats: ObjectStats) -> NDArray[np.float64]:
    """(U,) probability that each id of a view is named by a look-alike: a base rate,
    more far away (up to ``confusion_range_m``) and off the optical axis."""
    rates = (cfg.confusion_base, cfg.confusion_far, cfg.confusion_oblique)
    range_m = max(cfg.confusion_range_m, 1e-9)
    return confusion_probabilities(
        stats.depth_m, stats.off_axis_rad, stats.half_fov_rad, *rates, range_m
    )


def jittered(
    labels: NDArray[np.integer],
    index: LabelIndex,
    seen: NDArray[np.bool_],
    extents: NDArray[np.int64],
    jitter_px: int,
    rng: np.random.Generator,
) -> tuple[NDArray[np.integer], NDArray[np.int64]]:
    """The label image (H, W) with missed objects blanked and every seen object's mask
    eroded or dilated by a radius [px] in −jitter … +jitter (erosion by at most a
    quarter of its width; largest objects first, so a small object's dilation bleeds
    over a large neighbour, not the other way round; a dilation grows over objects and
    nothing, not the floor), and the (H, W) index into ``index.ids`` of each of its
    pixels — ``index.inv`` itself, updated in place (the last use of the original
    index; its ids and counts stay those of ``labels``). ``extents`` (U, 4): each id's
    pixel extent (:attr:`ObjectStats.extents`). Draws ``len(ids)`` integers from
    ``rng`` when ``jitter_px`` > 0."""
    ids = index.ids
    if jitter_px > 0:
        radii = rng.integers(-jitter_px, jitter_px + 1, size=len(ids))
    else:
        radii = np.zeros(len(ids), dtype=np.int64)
    order = np.argsort(-index.counts, kind="stable")
    zero = int(index.index_of(np.zeros(1, dtype=ids.dtype))[0])
    return jitter_labels(labels, index.inv, ids, seen, order, radii, extents, 1, zero)


@functools.lru_cache(maxsize=8)
def _gaussian_taps(sigma: float) -> NDArray[np.float64]:
    """(2r + 1,) taps of ``ndimage.gaussian_filter1d``'s kernel (truncated at 4 σ)."""
    radius = int(4.0 * sigma + 0.5)
    x = np.arange(-radius, radius + 1)
    taps = np.exp(-0.5 / (sigma * sigma) * x**2)
    taps = taps / taps.sum()
    taps.flags.writeable = False
    return taps


def blur_cells(grid: NDArray[np.float32], sigma_cells: float) -> NDArray[np.float32]:
    """``ndimage.gaussian_filter(grid, (σ, σ, 0))`` of a (h, w, C) float32 grid (the
    same sums in the same order, compiled)."""
    grid = np.ascontiguousarray(grid, dtype=np.float32)
    return blur_grid(grid, _gaussian_taps(float(sigma_cells)))
