"""OccupancyMap: hits, free-space clearing, decay, range limit and distance queries."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.mapping import OccupancyMap, OccupancyMapConfig

H, W = 48, 64
K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])


def _east_pose(t: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Camera at ``t`` looking along world +x (camera z → x, x → -y, y → -z)."""
    T = np.eye(4)
    T[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    T[:3, 3] = t
    return T


def _wall(depth: float) -> np.ndarray:
    return np.full((H, W), depth, np.float32)


def test_wall_becomes_occupied_at_its_depth_and_space_in_front_is_free() -> None:
    occ = OccupancyMap(OccupancyMapConfig(voxel_size_m=0.2))
    occ.integrate_depth(_wall(5.1), K, _east_pose(), pixel_stride=2)
    centers = occ.occupied_centers()
    assert len(centers) > 0
    np.testing.assert_allclose(centers[:, 0], 5.1)  # voxel [5.0, 5.2) along x
    half_width = 5.1 * 32 / 50  # the image's horizontal half-extent at 5.1 m
    assert centers[:, 1].max() == pytest.approx(half_width, abs=0.2)
    L = occ.log_odds_at([[5.1, 0.0, 0.0], [2.5, 0.0, 0.0], [0.1, 0.1, 0.1], [7.0, 0.0, 0.0]])
    assert L[0] == pytest.approx(0.85) and L[1] == pytest.approx(-0.4) and L[2] < 0
    assert L[3] == 0.0  # behind the wall: unknown


@pytest.mark.parametrize("discretize", [True, False])
def test_seen_through_voxels_are_cleared(discretize: bool) -> None:
    occ = OccupancyMap(OccupancyMapConfig(voxel_size_m=0.2, discretize_rays=discretize))
    for _ in range(3):
        occ.integrate_depth(_wall(5.1), K, _east_pose(), pixel_stride=1)
    before = occ.occupied_centers()
    assert np.all(np.isclose(before[:, 0], 5.1))
    for _ in range(6):  # the wall moved back: rays now pass through the old one
        occ.integrate_depth(_wall(8.1), K, _east_pose(), pixel_stride=1)
    after = occ.occupied_centers()
    old_still = np.isclose(after[:, 0], 5.1).sum()
    assert old_still <= 0.05 * len(before)
    assert np.isclose(after[:, 0], 8.1).sum() > 0.9 * len(after)
    assert occ.log_odds_at([[5.1, 0.1, 0.1]])[0] < occ.config.occupied_threshold


def test_log_odds_are_clamped() -> None:
    cfg = OccupancyMapConfig(voxel_size_m=0.2, clamp=(-1.0, 2.0))
    occ = OccupancyMap(cfg)
    for _ in range(6):
        occ.integrate_depth(_wall(3.1), K, _east_pose())
    L = occ.log_odds_at([[3.1, 0.0, 0.0], [1.0, 0.0, 0.0]])
    np.testing.assert_allclose(L, [2.0, -1.0])


def test_returns_beyond_max_range_only_clear() -> None:
    occ = OccupancyMap(OccupancyMapConfig(voxel_size_m=0.2, max_range_m=10.0))
    occ.integrate_depth(_wall(12.0), K, _east_pose(), pixel_stride=1)
    assert len(occ.occupied_centers()) == 0
    assert occ.log_odds_at([[9.5, 0.0, 0.0]])[0] < 0
    assert occ.log_odds_at([[11.0, 0.0, 0.0]])[0] == 0.0
    bad = _wall(3.1)
    bad[:, :32] = np.nan  # missing returns mark nothing
    occ.integrate_depth(bad, K, _east_pose((0.0, 0.0, 50.0)))
    assert occ.occupied_centers()[:, 1].max() < 0.1  # only the right image half (world -y)


def test_decay_fades_stale_geometry() -> None:
    occ = OccupancyMap(OccupancyMapConfig(voxel_size_m=0.2, decay_per_s=1.0))
    occ.integrate_depth(_wall(5.1), K, _east_pose(), t_s=0.0)
    assert len(occ.occupied_centers()) > 0
    occ.integrate_rays([0.0, 0.0, 0.0], np.zeros((0, 3)), t_s=0.5)
    assert len(occ.occupied_centers()) == 0
    assert occ.log_odds_at([[5.1, 0.0, 0.0]])[0] == pytest.approx(0.35, abs=1e-6)
    with pytest.raises(ValueError, match="^t_s"):
        occ.integrate_depth(_wall(5.1), K, _east_pose(), t_s=0.2)


def test_distance_queries_match_brute_force_and_refresh_lazily() -> None:
    rng = np.random.default_rng(0)
    occ = OccupancyMap(OccupancyMapConfig(voxel_size_m=0.25))
    q = rng.uniform(-6.0, 6.0, size=(500, 3))
    assert np.all(np.isinf(occ.distance_to_nearest(q)))
    assert occ.is_free(q, 1.0).all()
    for _ in range(2):  # second round: the cached tree must be rebuilt
        ends = rng.uniform(-5.0, 5.0, size=(300, 3))
        occ.integrate_rays([0.0, 0.0, 0.0], ends)
        centers = occ.occupied_centers()
        brute = np.linalg.norm(q[:, None, :] - centers[None, :, :], axis=2).min(axis=1)
        np.testing.assert_allclose(occ.distance_to_nearest(q), brute, rtol=1e-12)
        near = occ.distance_to_nearest(q, max_distance_m=1.0)
        np.testing.assert_allclose(near, np.where(brute < 1.0, brute, np.inf), rtol=1e-12)
        np.testing.assert_array_equal(occ.is_free(q, 0.5), brute > 0.5)
        below = occ.distance_to_nearest_below(q, 0.8)  # the planner's bounded query
        np.testing.assert_allclose(below, np.where(brute < 0.8, brute, np.inf), rtol=1e-12)
    on_center = occ.occupied_centers()[:1]
    assert not occ.is_free(on_center + [0.29, 0.0, 0.0], 0.3)[0]


def test_len_and_nbytes() -> None:
    occ = OccupancyMap()
    assert len(occ) == 0
    occ.integrate_depth(_wall(4.1), K, _east_pose())
    assert len(occ) > 0 and occ.nbytes > 0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"depth_m": np.ones((H, W), np.int16)}, "depth_m"),
        ({"K": np.eye(2)}, "K"),
        ({"T_world_cam": np.full((4, 4), np.nan)}, "T_world_cam"),
        ({"pixel_stride": 0}, "pixel_stride"),
    ],
)
def test_bad_depth_inputs_raise_naming_the_argument(kwargs: dict, name: str) -> None:
    args = {"depth_m": _wall(3.0), "K": K, "T_world_cam": _east_pose()}
    args.update(kwargs)
    with pytest.raises(ValueError, match=f"^{name}"):
        OccupancyMap().integrate_depth(**args)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"voxel_size_m": -1.0}, "voxel_size_m"),
        ({"hit_log_odds": -0.1}, "hit_log_odds"),
        ({"miss_log_odds": 0.1}, "miss_log_odds"),
        ({"clamp": (1.0, 2.0)}, "clamp"),
        ({"occupied_threshold": 5.0}, "occupied_threshold"),
        ({"decay_per_s": -1.0}, "decay_per_s"),
        ({"max_voxels": 0}, "max_voxels"),
    ],
)
def test_bad_config_raises_naming_the_field(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=f"^{name}"):
        OccupancyMapConfig(**kwargs)


def test_bad_query_inputs() -> None:
    occ = OccupancyMap()
    with pytest.raises(ValueError, match="^points"):
        occ.distance_to_nearest(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="^radius_m"):
        occ.is_free(np.zeros((3, 3)), -1.0)
    with pytest.raises(ValueError, match="^max_distance_m"):
        occ.distance_to_nearest(np.zeros((3, 3)), max_distance_m=np.nan)
    with pytest.raises(ValueError, match="^bound_m"):
        occ.distance_to_nearest_below(np.zeros((3, 3)), 0.0)
    with pytest.raises(ValueError, match="^is_hit"):
        occ.integrate_rays(np.zeros(3), np.ones((2, 3)), is_hit=np.ones(2))
