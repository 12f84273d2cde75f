"""Free-space traversal: the compiled walk equals the NumPy formulation, and a map
integrated with it equals one integrated the way the map did before the kernel."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from dfm2.mapping import OccupancyMap, OccupancyMapConfig
from dfm2.mapping import ray_traversal as rt
from dfm2.mapping.voxel_keys import key_centers, pack_keys, voxel_coords
from dfm2.perception.backprojection import backproject

needs_numba = pytest.mark.skipif(rt.numba is None, reason="numba not installed")


def _rays(rng: np.random.Generator, count: int, max_len_m: float, step_m: float):
    """(origin, unit dirs, samples per ray) for rays of random length, some empty."""
    origin = rng.uniform(-5.0, 5.0, 3)
    dirs = rng.normal(size=(count, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    n = np.floor(rng.uniform(0.0, max_len_m, count) / step_m).astype(np.int64)
    n[1 :: max(1, count // 10)] = 0  # rays that stop before their first sample
    return origin, dirs, n


@needs_numba
@pytest.mark.parametrize(("count", "max_len_m"), [(1, 3.0), (200, 2.0), (800, 12.0), (50, 400.0)])
def test_compiled_walk_equals_numpy(count: int, max_len_m: float) -> None:
    rng = np.random.default_rng(count)
    vs = 0.2
    origin, dirs, n = _rays(rng, count, max_len_m, 0.5 * vs)
    got = rt.traverse(origin, dirs, n, 0.5 * vs, vs)
    want = rt.traverse(origin, dirs, n, 0.5 * vs, vs, compiled=False)
    np.testing.assert_array_equal(got, want)
    assert got.dtype == np.int64 and np.all(np.diff(got) > 0)


@needs_numba
def test_both_paths_of_the_walk_give_sorted_unique_voxels() -> None:
    rng = np.random.default_rng(7)
    origin, dirs, n = _rays(rng, 40, 300.0, 0.1)  # bounding box too large for a bitmap
    ijk, distinct = rt._walk(origin, dirs, n, 0.1, 5.0)
    assert not distinct
    origin, dirs, n = _rays(rng, 400, 2.0, 0.1)  # a frustum-sized box: the bitmap
    ijk, distinct = rt._walk(origin, dirs, n, 0.1, 5.0)
    keys = pack_keys(ijk)
    assert distinct and np.all(np.diff(keys) > 0)
    np.testing.assert_array_equal(keys, rt.traverse(origin, dirs, n, 0.1, 0.2, compiled=False))
    for compiled in (True, False):
        assert rt.traverse(origin, dirs, np.zeros_like(n), 0.1, 0.2, compiled=compiled).size == 0


# -- the map, against the integration as it was written before the compiled walk -----------
def _reference_free_keys(c: OccupancyMapConfig, origin, ends, hit) -> np.ndarray:
    vs = c.voxel_size_m
    step = 0.5 * vs
    vec = ends - origin
    length = np.sqrt(np.einsum("ij,ij->i", vec, vec))
    dirs = vec / np.maximum(length, 1e-12)[:, None]
    reach = np.where(hit, length - step, length)
    n = np.where(reach >= 0, np.floor(np.maximum(reach, 0.0) / step).astype(np.int64) + 1, 0)
    total = int(n.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    chunk = c.max_samples_per_chunk
    cuts = np.searchsorted(np.cumsum(n), np.arange(chunk, total, chunk), side="right")
    parts = []
    for a, b in itertools.pairwise(np.unique(np.r_[0, cuts, n.size])):
        nn = n[a:b]
        ray = np.repeat(np.arange(a, b), nn)
        j = np.arange(int(nn.sum())) - np.repeat(np.cumsum(nn) - nn, nn)
        pts = origin + dirs[ray] * (j * step)[:, None]
        k = pack_keys(np.floor(pts * (1.0 / vs)).astype(np.int64))
        parts.append(np.unique(k[np.r_[True, k[1:] != k[:-1]]]))
    return np.unique(np.concatenate(parts))


def reference_integrate(occ: OccupancyMap, depth, K, T, stride: int) -> None:
    """One depth image into ``occ`` (no time stamps), the NumPy way."""
    c, vs = occ.config, occ.config.voxel_size_m
    bp = backproject(depth, K, T, max_range_m=np.inf, pixel_stride=stride)
    o = np.asarray(T, dtype=float)[:3, 3]
    far = bp.depth_m > c.max_range_m
    ends = bp.points_world.copy()
    ends[far] = o + (ends[far] - o) * (c.max_range_m / bp.depth_m[far])[:, None]
    hit = ~far
    hit_keys = np.unique(pack_keys(voxel_coords(ends[hit], vs)))
    if c.discretize_rays:
        far_keys = np.unique(pack_keys(voxel_coords(ends[~hit], vs)))
        ends = key_centers(np.concatenate([hit_keys, far_keys]), vs)
        hit = np.arange(len(ends)) < hit_keys.size
    free = _reference_free_keys(c, o, ends, hit)
    free = free[~np.isin(free, hit_keys, assume_unique=True)]
    keys = np.concatenate([free, hit_keys])
    occ._calls += 1
    order = np.argsort(keys)
    rows, _ = occ._store.upsert(keys[order], float(occ._calls), np.ones(keys.size, np.int64), "d")
    delta = np.where(order >= free.size, c.hit_log_odds, c.miss_log_odds)
    L = occ._store.column("log_odds")
    L[rows] = np.clip(L[rows] + delta, c.clamp[0], c.clamp[1])


def _assert_same_maps(a: OccupancyMap, b: OccupancyMap) -> None:
    sa, sb = a._store.state(("log_odds",)), b._store.state(("log_odds",))
    assert sa.keys() == sb.keys()
    for name in sa:
        np.testing.assert_array_equal(sa[name], sb[name], err_msg=name)
    np.testing.assert_array_equal(a.occupied_centers(), b.occupied_centers())


def _pose(rng: np.random.Generator) -> np.ndarray:
    """A random camera pose (rotation from a QR decomposition, det +1)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = q, rng.uniform(-3.0, 3.0, 3)
    return T


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize(
    "config",
    [
        OccupancyMapConfig(voxel_size_m=0.2, max_range_m=12.0),
        OccupancyMapConfig(voxel_size_m=0.1, max_range_m=6.0, discretize_rays=False),
        OccupancyMapConfig(voxel_size_m=0.25, max_samples_per_chunk=2000),
    ],
)
def test_map_equals_the_reference_on_seeded_random_depth(
    config: OccupancyMapConfig, compiled: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    if not compiled:  # as without numba
        monkeypatch.setattr(rt, "_walk", None)
    rng = np.random.default_rng(11)
    K = np.array([[60.0, 0.0, 39.5], [0.0, 60.0, 29.5], [0.0, 0.0, 1.0]])
    new, ref = OccupancyMap(config), OccupancyMap(config)
    for _ in range(8):
        depth = rng.uniform(0.05, 25.0, (60, 80)).astype(np.float32)
        depth[rng.random(depth.shape) < 0.1] = rng.choice([0.0, np.nan, np.inf])
        T, stride = _pose(rng), int(rng.integers(1, 4))
        new.integrate_depth(depth, K, T, pixel_stride=stride)
        reference_integrate(ref, depth, K, T, stride)
    assert len(new) > 1000
    _assert_same_maps(new, ref)


@pytest.mark.slow
def test_map_equals_the_reference_on_a_flown_frame_sequence() -> None:
    pytest.importorskip("PyFlyt")
    from dataclasses import replace

    from dfm2.sim.drone.warehouse import generate
    from dfm2.sim.drone.world import DroneWorld
    from dfm2.types import VelocityCommand

    scenario = generate(3)
    scenario = replace(scenario, camera=replace(scenario.camera, width_px=160, height_px=120))
    world = DroneWorld()
    try:
        obs = world.reset(scenario, seed=3)
        frames = [obs.frame]
        for k in range(60):  # 3 s ahead, turning: 30 frames at 10 Hz
            obs = world.step(VelocityCommand(1.0, 0.0, 0.0, 0.3 * np.sin(k / 10)))
            if obs.frame is not None:
                frames.append(obs.frame)
            if obs.done:
                break
    finally:
        world.close()
    assert len(frames) >= 10
    config = OccupancyMapConfig(voxel_size_m=0.2, max_range_m=12.0)  # the agent's
    new, ref = OccupancyMap(config), OccupancyMap(config)
    for f in frames:
        new.integrate_depth(f.depth_m, f.K, f.T_world_cam, pixel_stride=4)
        reference_integrate(ref, f.depth_m, f.K, f.T_world_cam, 4)
    assert len(new.occupied_centers()) > 100
    _assert_same_maps(new, ref)
