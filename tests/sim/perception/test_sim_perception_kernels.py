"""The compiled loops of the simulated perception model against plain NumPy/SciPy
references of the same rules: per-id statistics (``np.bincount``,
``ndimage.find_objects``), mask jitter (``ndimage.binary_dilation`` /
``binary_erosion`` per object), the grid blur (``ndimage.gaussian_filter``), box
outlines and the miss/confusion probabilities."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.perception import perception_preset
from dfm2.sim.perception.kernels import (
    blur_grid,
    cell_counts,
    id_stats,
    index_boxes,
    jitter_labels,
    visible_fractions,
)
from dfm2.sim.perception.views import (
    ObjectStats,
    blur_cells,
    box_corners,
    confusion_probability,
    detection_probability,
    jittered,
    label_index,
    object_stats,
)

H, W = 48, 64
K = np.array([[40.0, 0.0, 31.5], [0.0, 40.0, 23.5], [0.0, 0.0, 1.0]])


def _blobs(seed: int, n: int = 9, floor_rows: int = 12) -> np.ndarray:
    """(H, W) int32 label image: nothing (0), a floor band (1) and ``n`` overlapping
    rectangles (ids 2 …), some cut by the image border."""
    rng = np.random.default_rng(seed)
    labels = np.zeros((H, W), np.int32)
    labels[-floor_rows:] = 1
    for i in range(2, n + 2):
        r0, c0 = rng.integers(-4, H - 3), rng.integers(-4, W - 3)
        h, w = rng.integers(1, 20), rng.integers(1, 24)
        labels[max(r0, 0) : max(r0 + h, 0), max(c0, 0) : max(c0 + w, 0)] = i
    return labels


@pytest.mark.parametrize(("seed", "stride"), [(1, 8), (2, 5), (3, 64)])
def test_cell_counts_are_bincount_of_cell_and_index(seed: int, stride: int) -> None:
    inv = label_index(_blobs(seed)).inv
    n = int(inv.max()) + 2
    w = -(-W // stride)
    cell = (np.arange(H) // stride)[:, None] * w + (np.arange(W) // stride)[None, :]
    want = np.bincount((cell * n + inv).ravel(), minlength=-(-H // stride) * w * n)
    assert np.array_equal(cell_counts(inv, stride, n), want.reshape(-1, n))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_index_boxes_are_find_objects_of_each_index(seed: int) -> None:
    inv = label_index(_blobs(seed)).inv
    n = int(inv.max()) + 2  # the last index has no pixels
    boxes = index_boxes(inv, n)
    for k, sl in enumerate(ndimage.find_objects(inv + 1, max_label=n)):
        want = (0, 0, 0, 0) if sl is None else (sl[0].start, sl[0].stop, sl[1].start, sl[1].stop)
        assert tuple(boxes[k]) == want, k
    assert tuple(boxes[-1]) == (0, 0, 0, 0)


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_id_stats_match_bincount_and_find_objects(seed: int) -> None:
    labels = _blobs(seed)
    rng = np.random.default_rng(seed + 10)
    depth = rng.uniform(0.5, 9.0, (H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.1] = np.nan
    depth[rng.random((H, W)) < 0.05] = 0.0
    depth[rng.random((H, W)) < 0.05] = np.inf
    depth[labels == 3] = np.nan  # an object without any return
    index = label_index(labels)
    inv, U = index.inv, len(index.ids)
    mean_depth, off_axis, extents = id_stats(inv, depth, index.counts, K)

    ok = np.isfinite(depth) & (depth > 0)
    n_ok = np.bincount(inv.ravel(), weights=ok.ravel(), minlength=U)
    d_sum = np.bincount(inv.ravel(), weights=np.where(ok, depth, 0.0).ravel(), minlength=U)
    ref_depth = np.where(n_ok > 0, d_sum / np.maximum(n_ok, 1), np.inf)
    np.testing.assert_array_equal(mean_depth, ref_depth)  # same sums, same order
    if 3 in index.ids.tolist():
        assert mean_depth[index.ids.tolist().index(3)] == np.inf

    rows, cols = np.indices((H, W))
    r_c = np.bincount(inv.ravel(), weights=rows.ravel(), minlength=U) / index.counts
    c_c = np.bincount(inv.ravel(), weights=cols.ravel(), minlength=U) / index.counts
    x, y = (c_c - K[0, 2]) / K[0, 0], (r_c - K[1, 2]) / K[1, 1]
    np.testing.assert_allclose(off_axis, np.arctan(np.hypot(x, y)), rtol=1e-14, atol=1e-15)

    for k, sl in enumerate(ndimage.find_objects(inv + 1)):
        assert tuple(extents[k]) == (sl[0].start, sl[0].stop, sl[1].start, sl[1].stop)


def _jitter_reference(labels, index, seen, extents, radii) -> np.ndarray:
    """The jitter rule written with scipy.ndimage, one object at a time."""
    out = np.where(seen[index.inv], labels, 0)
    for k in np.argsort(-index.counts, kind="stable"):
        i, r = int(index.ids[k]), int(radii[k])
        if i == 0 or not seen[k]:
            continue
        r0, r1, c0, c1 = extents[k]
        if r < 0:
            r = -min(-r, min(r1 - r0, c1 - c0) // 4)
        if r == 0:
            continue
        a = abs(r)
        crop = out[max(r0 - a, 0) : min(r1 + a, H), max(c0 - a, 0) : min(c1 + a, W)]
        mask = crop == i
        if r > 0:
            grown = ndimage.binary_dilation(mask, iterations=a)
            crop[grown & (crop != 1)] = i
        else:
            kept = ndimage.binary_erosion(mask, iterations=a, border_value=1)
            crop[mask & ~kept] = 0
    return out


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
def test_mask_jitter_matches_ndimage_morphology(seed: int) -> None:
    labels = _blobs(seed, n=12)
    index = label_index(labels)
    extents = id_stats(index.inv, np.ones((H, W), np.float32), index.counts, K)[2]
    rng = np.random.default_rng(seed)
    seen = (rng.random(len(index.ids)) < 0.8) & (index.ids != 0)
    radii = rng.integers(-4, 5, size=len(index.ids))
    zero = int(index.index_of(np.zeros(1, np.int32))[0])
    order = np.argsort(-index.counts, kind="stable")
    inv = index.inv.copy()
    out, out_inv = jitter_labels(labels, inv, index.ids, seen, order, radii, extents, 1, zero)
    assert out_inv is inv  # updated in place
    ref = _jitter_reference(labels, index, seen, extents, radii)
    np.testing.assert_array_equal(out, ref)
    np.testing.assert_array_equal(out_inv, index.index_of(ref))
    assert not np.array_equal(out, np.where(seen[index.inv], labels, 0))  # it did jitter


def test_jittered_draws_its_radii_and_leaves_the_labels_alone() -> None:
    labels = _blobs(7)
    before = labels.copy()
    extents = id_stats(label_index(labels).inv, np.ones((H, W)), label_index(labels).counts, K)[2]
    seen = label_index(labels).ids != 0

    def jitter(px: int) -> tuple[np.ndarray, np.ndarray]:
        index = label_index(labels)  # a fresh index: jittered updates its inv in place
        out, inv = jittered(labels, index, seen, extents, px, np.random.default_rng(5))
        assert inv is index.inv
        return out, inv

    (a, inv_a), (b, _) = jitter(3), jitter(3)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(labels, before)
    np.testing.assert_array_equal(inv_a, label_index(labels).index_of(a))
    assert not np.array_equal(a, labels)
    np.testing.assert_array_equal(jitter(0)[0], labels)  # nothing missed, no jitter


@pytest.mark.parametrize(
    ("shape", "sigma"),
    [((23, 30, 40), 0.5), ((12, 15, 9), 1.0), ((3, 2, 5), 2.0), ((1, 7, 3), 1.0)],
)
def test_grid_blur_is_ndimage_gaussian_filter_exactly(shape, sigma) -> None:
    grid = np.random.default_rng(3).random(shape).astype(np.float32)
    ref = ndimage.gaussian_filter(grid, sigma=(sigma, sigma, 0))
    np.testing.assert_array_equal(blur_cells(grid, sigma), ref)
    taps = np.array([0.25, 0.5, 0.25])
    assert blur_grid(grid, taps).dtype == np.float32


def test_visible_fractions_match_projected_outlines() -> None:
    boxes = BoxSet.from_boxes(
        [
            ((0.0, 0.0, 6.0), (2.0, 1.0, 1.5), 0.3),
            ((3.0, 1.0, 4.0), (1.0, 1.0, 1.0), 0.0),
            ((0.0, 0.0, -5.0), (1.0, 1.0, 1.0), 0.0),
        ]
    )
    corners = box_corners(boxes)
    pose = np.eye(4)
    ids = np.array([0, 1, 2, 3, 4], np.int32)
    counts = np.array([500, 900, 50, 40, 30], np.int64)
    vis = visible_fractions(ids, counts, corners, pose, K, H, W)
    cam = np.matmul(corners - pose[:3, 3], pose[:3, :3])
    z = np.maximum(cam[..., 2], 0.05)
    u = np.clip(K[0, 0] * cam[..., 0] / z + K[0, 2], 0, W)
    v = np.clip(K[1, 1] * cam[..., 1] / z + K[1, 2], 0, H)
    area = (u.max(1) - u.min(1)) * (v.max(1) - v.min(1))
    expected = np.ones(5)
    for k, b in ((2, 0), (3, 1), (4, 2)):
        if area[b] > 0:
            expected[k] = min(1.0, counts[k] / area[b])
    np.testing.assert_allclose(vis, expected, rtol=1e-12)
    assert vis[0] == vis[1] == 1.0  # nothing and the floor are not boxes
    assert vis[2] < 1.0  # a large box, partly covered


def test_probabilities_follow_their_formulas() -> None:
    cfg = perception_preset("realistic")
    depth = np.array([1.0, 8.0, 30.0, np.inf])
    stats = ObjectStats(
        depth,
        np.array([0.0, 0.3, 0.6, 0.1]),
        np.array([1.0, 0.5, 0.2, 1.0]),
        np.zeros((4, 4), np.int64),
        0.6,
    )
    counts = np.array([4000, 300, 20, 10])
    p = detection_probability(cfg, stats, counts)
    ref = cfg.detect_max / (1 + (depth / cfg.detect_half_range_m) ** 2)
    ref = ref * (1 - np.exp(-counts / cfg.detect_area_px)) * stats.visible_fraction**0.5
    np.testing.assert_allclose(p, ref, rtol=1e-13)
    assert p[3] == 0.0  # no return at all: never detected
    q = confusion_probability(cfg, stats)
    far = np.minimum(depth / cfg.confusion_range_m, 1.0)
    oblique = np.minimum(stats.off_axis_rad / 0.6, 1.0)
    ref_q = cfg.confusion_base + cfg.confusion_far * far + cfg.confusion_oblique * oblique
    np.testing.assert_allclose(q, np.clip(ref_q, 0, 1), rtol=1e-13)
    assert np.all(np.diff(q[:3]) > 0)  # farther and more oblique: confused more often


def test_object_stats_refuses_a_depth_of_another_shape() -> None:
    index = label_index(_blobs(1))
    with pytest.raises(ValueError, match="depth_m: shape"):
        object_stats(index, np.ones((H, W + 1)), K, None, np.zeros((0, 8, 3)))
    stats = object_stats(index, np.full((H, W), 2, np.int16), K, None, np.zeros((0, 8, 3)))
    assert np.all(stats.depth_m == 2.0)  # integer depth is read as metres
    assert math.isclose(stats.half_fov_rad, math.atan(32.5 / 40.0))
