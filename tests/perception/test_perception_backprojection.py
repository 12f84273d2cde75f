"""Back-projection of depth pixels to world points and patch feature look-up."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.perception.backprojection import (
    backproject,
    backproject_frame,
    features_at_pixels,
    patch_index,
)
from dfm2.perception.base import DenseFeatures

H, W = 24, 32
K = np.array([[40.0, 0.0, 15.5], [0.0, 40.0, 11.5], [0.0, 0.0, 1.0]])
# Camera looking east (world +x): camera z → world x, camera x → world -y, camera y → world -z.
R_EAST = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _pose(R: np.ndarray = R_EAST, t: tuple[float, float, float] = (1.0, 2.0, 1.5)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_fronto_parallel_plane_lands_on_world_plane() -> None:
    depth = np.full((H, W), 3.0, np.float32)
    T = _pose()
    bp = backproject(depth, K, T)
    assert bp.points_world.shape == (H * W, 3) and bp.points_world.dtype == np.float64
    assert bp.pixel_rc.shape == (H * W, 2) and np.issubdtype(bp.pixel_rc.dtype, np.integer)
    np.testing.assert_allclose(bp.points_world[:, 0], 1.0 + 3.0)  # plane x = t_x + depth
    # the principal point pixel looks straight ahead; right in the image = world -y, down = -z
    rc = bp.pixel_rc
    x_cam = (rc[:, 1] - K[0, 2]) / K[0, 0] * 3.0
    y_cam = (rc[:, 0] - K[1, 2]) / K[1, 1] * 3.0
    np.testing.assert_allclose(bp.points_world[:, 1], 2.0 - x_cam)
    np.testing.assert_allclose(bp.points_world[:, 2], 1.5 - y_cam)
    np.testing.assert_allclose(bp.depth_m, 3.0)


def test_tilted_plane_under_rotated_pose_matches_projection() -> None:
    """Every point reprojects to its pixel with its depth, for a generic pose."""
    rng = np.random.default_rng(0)
    depth = (2.0 + 0.05 * np.arange(W)[None, :] + 0.1 * np.arange(H)[:, None]).astype(np.float32)
    T = _pose(_rot_z(0.7) @ R_EAST, (-3.0, 0.5, 2.0))
    mask = rng.random((H, W)) < 0.5
    bp = backproject(depth, K, T, mask=mask)
    assert len(bp) == mask.sum()
    p_cam = (bp.points_world - T[:3, 3]) @ T[:3, :3]  # world → camera: Rᵀ (p - t)
    uv = (p_cam @ K.T)[:, :2] / p_cam[:, 2:3]
    np.testing.assert_allclose(uv[:, 0], bp.pixel_rc[:, 1], atol=1e-9)
    np.testing.assert_allclose(uv[:, 1], bp.pixel_rc[:, 0], atol=1e-9)
    np.testing.assert_allclose(p_cam[:, 2], depth[bp.pixel_rc[:, 0], bp.pixel_rc[:, 1]], rtol=1e-6)


def test_invalid_depths_are_dropped() -> None:
    depth = np.full((H, W), 2.0, np.float32)
    bad = {(0, 0): 0.0, (1, 1): -1.0, (2, 2): np.nan, (3, 3): np.inf, (4, 4): 25.0}
    for (r, c), v in bad.items():
        depth[r, c] = v
    bp = backproject(depth, K, _pose(), max_range_m=20.0)
    assert len(bp) == H * W - len(bad)
    kept = {tuple(rc) for rc in bp.pixel_rc.tolist()}
    assert not kept & set(bad)
    assert len(backproject(depth, K, _pose(), max_range_m=np.inf)) == H * W - 4  # 25 m kept


def test_mask_and_stride_select_pixels() -> None:
    depth = np.full((H, W), 2.0, np.float32)
    mask = np.zeros((H, W), bool)
    mask[4:12, 8:20] = True
    bp = backproject(depth, K, _pose(), mask=mask, pixel_stride=2)
    assert len(bp) == 4 * 6
    assert np.all(bp.pixel_rc % 2 == 0)
    assert mask[bp.pixel_rc[:, 0], bp.pixel_rc[:, 1]].all()
    assert len(backproject(depth, K, _pose(), mask=np.zeros((H, W), bool))) == 0


@pytest.mark.parametrize(("stride", "max_range"), [(1, 20.0), (2, 20.0), (1, np.inf)])
def test_a_mask_keeps_exactly_its_pixels_of_the_unmasked_projection(stride, max_range) -> None:
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.5, 30.0, (H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.2] = np.nan
    depth[rng.random((H, W)) < 0.1] = np.inf
    depth[rng.random((H, W)) < 0.1] = 0.0
    mask = rng.random((H, W)) < 0.3
    T = _pose(_rot_z(0.4) @ R_EAST)
    full = backproject(depth, K, T, max_range_m=max_range, pixel_stride=stride)
    masked = backproject(depth, K, T, mask=mask, max_range_m=max_range, pixel_stride=stride)
    inside = mask[full.pixel_rc[:, 0], full.pixel_rc[:, 1]]
    assert 0 < len(masked) == int(inside.sum()) < len(full)
    assert np.array_equal(masked.pixel_rc, full.pixel_rc[inside])  # row-major, as before
    # (a BLAS may round an (N, 3) @ (3, 3) product by N's blocking: 1e-12 m)
    np.testing.assert_allclose(masked.points_world, full.points_world[inside], rtol=0, atol=1e-12)
    assert np.array_equal(masked.depth_m, full.depth_m[inside])


def test_backproject_frame_uses_the_frame_fields() -> None:
    from dfm2.monitor.buffer import Frame

    depth = np.full((H, W), 2.0, np.float32)
    frame = Frame(0.0, np.zeros((H, W, 3), np.uint8), depth, K, _pose())
    np.testing.assert_array_equal(
        backproject_frame(frame).points_world, backproject(depth, K, _pose()).points_world
    )


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"depth_m": np.ones((H, W, 1), np.float32)}, "depth_m"),
        ({"depth_m": np.ones((H, W), np.int32)}, "depth_m"),
        ({"depth_m": np.ones((0, 0), np.float32)}, "depth_m"),
        ({"K": np.eye(4)}, "K"),
        ({"K": np.array([[np.nan, 0, 1], [0, 1, 1], [0, 0, 1.0]])}, "K"),
        ({"K": np.array([[-40.0, 0, 1], [0, 40, 1], [0, 0, 1.0]])}, "K"),
        ({"K": np.array([[40.0, 0, 1], [0, 40, 1], [0, 1, 1.0]])}, "K"),
        ({"T_world_cam": np.eye(3)}, "T_world_cam"),
        ({"T_world_cam": np.full((4, 4), np.nan)}, "T_world_cam"),
        ({"T_world_cam": np.diag([2.0, 1.0, 1.0, 1.0])}, "T_world_cam"),
        ({"T_world_cam": np.diag([-1.0, 1.0, 1.0, 1.0])}, "T_world_cam"),  # reflection
        ({"mask": np.ones((H, W), np.uint8)}, "mask"),
        ({"mask": np.ones((H, W + 1), bool)}, "mask"),
        ({"max_range_m": 0.0}, "max_range_m"),
        ({"max_range_m": np.nan}, "max_range_m"),
        ({"pixel_stride": 0}, "pixel_stride"),
        ({"pixel_stride": 1.5}, "pixel_stride"),
    ],
)
def test_bad_inputs_raise_naming_the_argument(kwargs: dict, name: str) -> None:
    args = {"depth_m": np.full((H, W), 2.0, np.float32), "K": K, "T_world_cam": _pose()}
    args.update(kwargs)
    with pytest.raises(ValueError, match=f"^{name}"):
        backproject(**args)


def test_features_at_pixels_picks_the_patch_and_clips() -> None:
    rng = np.random.default_rng(1)
    stride, D = 8, 5
    f = rng.normal(size=(4, 4, D)).astype(np.float32)  # 26 x 30 image: partial last cells
    feats = DenseFeatures(f, stride, (26, 30))
    rc = np.array([[0, 0], [7, 7], [8, 0], [25, 29], [16, 24]])
    np.testing.assert_array_equal(
        features_at_pixels(feats, rc), f[[0, 0, 1, 3, 2], [0, 0, 0, 3, 3]]
    )
    np.testing.assert_array_equal(patch_index(feats, rc), [0, 0, 4, 15, 11])
    assert features_at_pixels(feats, np.zeros((0, 2), np.int64)).shape == (0, D)
    # a grid that does not tile the image at the stride spans it evenly (clipped at the edge)
    even = DenseFeatures(f[:2, :2], stride, (26, 30))
    np.testing.assert_array_equal(patch_index(even, rc), [0, 0, 0, 3, 3])
    with pytest.raises(ValueError, match="^pixel_rc"):
        features_at_pixels(feats, np.array([[26, 0]]))
    with pytest.raises(ValueError, match="^pixel_rc"):
        features_at_pixels(feats, np.array([[0.5, 0.0]]))


def test_patch_index_agrees_with_hotspot_upsampling() -> None:
    hotspots = pytest.importorskip("dfm2.perception.hotspots")
    rng = np.random.default_rng(2)
    for h, w, shape in ((3, 4, (24, 32)), (4, 4, (26, 30)), (2, 3, (26, 30))):
        f = rng.normal(size=(h, w, 6)).astype(np.float32)
        feats = DenseFeatures(f, 8, shape)
        res = hotspots.hotspot_search(feats, f.reshape(-1, 6), thresholds=0.999)
        rr, cc = np.indices(shape)
        rc = np.c_[rr.ravel(), cc.ravel()]
        # entry j is cell j's own feature, so the pixel's best entry is its cell
        np.testing.assert_array_equal(patch_index(feats, rc), res.best_entry.ravel())
