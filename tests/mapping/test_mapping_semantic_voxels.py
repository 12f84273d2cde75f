"""SemanticVoxelMap: vectorised integration vs a per-point reference, eviction,
hazard instances, queries and persistence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dfm2.mapping import HazardInstance, SemanticVoxelMap, SemanticVoxelMapConfig

D, K = 16, 3


def naive_integrate(
    state: dict, points, features, weights, scores, stamp: float, voxel: float, reduction: str
) -> None:
    """Reference: one point at a time, running means updated incrementally."""
    for p, f, w, s in zip(points, features, weights, scores, strict=True):
        key = tuple(int(v) for v in np.floor(p / voxel))
        v = state.setdefault(
            key, {"f": np.zeros(D), "w": 0.0, "hits": 0, "s": np.full(K, np.nan), "sw": 0.0}
        )
        v["w"] += w
        v["f"] = v["f"] + w * (f - v["f"]) / v["w"]
        v["hits"] += 1
        v["stamp"] = stamp
        if reduction == "max":
            v["s"] = np.fmax(v["s"], s)
        else:
            v["sw"] += w
            v["s"] = np.where(np.isnan(v["s"]), s, v["s"] + w * (s - v["s"]) / v["sw"])


def _random_batch(rng: np.random.Generator, n: int):
    pts = rng.uniform(-1.0, 1.0, size=(n, 3))  # 0.25 m voxels: 512 cells, several points each
    feats = rng.normal(size=(n, D))
    feats /= np.linalg.norm(feats, axis=1, keepdims=True)
    return pts, feats, rng.uniform(0.2, 2.0, n), rng.uniform(-1.0, 1.0, size=(n, K))


def _by_center(vmap: SemanticVoxelMap) -> dict:
    vox = vmap.voxels()
    keys = [tuple(int(v) for v in np.floor(c / vmap.config.voxel_size_m)) for c in vox.centers_m]
    return {k: i for i, k in enumerate(keys)}, vox


@pytest.mark.parametrize("reduction", ["max", "mean"])
def test_integrate_equals_naive_per_point_reference(reduction: str) -> None:
    rng = np.random.default_rng(0)
    cfg = SemanticVoxelMapConfig(
        voxel_size_m=0.25, feature_dtype="float32", score_reduction=reduction
    )
    vmap = SemanticVoxelMap(D, cfg)
    ref: dict = {}
    for step in range(3):
        pts, feats, w, s = _random_batch(rng, 1500)
        vmap.integrate(pts, feats, weights=w, entry_scores=s, stamp=10.0 + step)
        naive_integrate(ref, pts, feats, w, s, 10.0 + step, 0.25, reduction)
    index, vox = _by_center(vmap)
    assert set(index) == set(ref) and len(vmap) == len(ref)
    order = [index[k] for k in ref]
    np.testing.assert_allclose(vox.features[order], [v["f"] for v in ref.values()], atol=1e-6)
    np.testing.assert_allclose(vox.weights[order], [v["w"] for v in ref.values()], rtol=1e-6)
    np.testing.assert_array_equal(vox.hits[order], [v["hits"] for v in ref.values()])
    np.testing.assert_array_equal(vox.stamps[order], [v["stamp"] for v in ref.values()])
    np.testing.assert_allclose(vox.scores[order], [v["s"] for v in ref.values()], atol=1e-6)


def test_feature_table_with_index_equals_per_point_features() -> None:
    rng = np.random.default_rng(1)
    table = rng.normal(size=(40, D)).astype(np.float32)
    idx = rng.integers(0, 40, 3000)
    pts = rng.uniform(0.0, 1.0, size=(3000, 3))
    w = rng.uniform(0.5, 1.5, 3000)
    cfg = SemanticVoxelMapConfig(voxel_size_m=0.2, feature_dtype="float32")
    a = SemanticVoxelMap(D, cfg).integrate(pts, table, weights=w, feature_index=idx)
    b = SemanticVoxelMap(D, cfg).integrate(pts, table[idx], weights=w)
    np.testing.assert_allclose(a.voxels().features, b.voxels().features, atol=1e-6)
    np.testing.assert_array_equal(a.voxels().hits, b.voxels().hits)


def test_repeated_integration_is_a_running_mean() -> None:
    vmap = SemanticVoxelMap(2, SemanticVoxelMapConfig(voxel_size_m=1.0, feature_dtype="float32"))
    p = np.array([[0.5, 0.5, 0.5]])
    for f, w in (([1.0, 0.0], 1.0), ([0.0, 1.0], 3.0), ([1.0, 1.0], 4.0)):
        vmap.integrate(p, np.array([f]), weights=[w])
    vox = vmap.voxels()
    np.testing.assert_allclose(vox.features[0], [(1 + 4) / 8, (3 + 4) / 8], atol=1e-7)
    assert vox.weights[0] == 8.0 and vox.hits[0] == 3 and vox.stamps[0] == 3.0
    np.testing.assert_allclose(vox.centers_m, [[0.5, 0.5, 0.5]])


def test_float16_features_stay_close_to_float32() -> None:
    rng = np.random.default_rng(2)
    pts, feats, w, _ = _random_batch(rng, 2000)
    f16 = SemanticVoxelMap(D, SemanticVoxelMapConfig(voxel_size_m=0.25))
    f32 = SemanticVoxelMap(D, SemanticVoxelMapConfig(voxel_size_m=0.25, feature_dtype="float32"))
    for m in (f16, f32):
        m.integrate(pts, feats, weights=w)
    assert f16.voxels().features.dtype == np.float16
    np.testing.assert_allclose(f16.voxels().features, f32.voxels().features, atol=1e-3)
    assert f16.bytes_per_voxel < f32.bytes_per_voxel


def test_eviction_keeps_the_bound_and_drops_least_recently_updated() -> None:
    cfg = SemanticVoxelMapConfig(voxel_size_m=1.0, max_voxels=10, evict_fraction=0.0)
    vmap = SemanticVoxelMap(2, cfg)
    f = np.ones((1, 2))
    for i in range(10):  # voxel i at x = i, stamp i
        vmap.integrate([[i + 0.5, 0.5, 0.5]], f, stamp=float(i))
    vmap.integrate([[2.5, 0.5, 0.5]], f, stamp=20.0)  # refresh voxel 2
    vmap.integrate([[20.5, 0.5, 0.5], [21.5, 0.5, 0.5], [22.5, 0.5, 0.5]], f[[0, 0, 0]], stamp=21.0)
    assert len(vmap) == 10
    xs = sorted(vmap.centers()[:, 0].tolist())
    assert xs == [2.5, 4.5, 5.5, 6.5, 7.5, 8.5, 9.5, 20.5, 21.5, 22.5]  # 0, 1, 3 evicted


def test_eviction_with_headroom_and_fewest_hits_policy() -> None:
    cfg = SemanticVoxelMapConfig(
        voxel_size_m=1.0, max_voxels=100, evict_fraction=0.2, eviction="fewest_hits"
    )
    vmap = SemanticVoxelMap(2, cfg)
    xs = np.arange(100) + 0.5
    pts = np.c_[xs, np.full(100, 0.5), np.full(100, 0.5)]
    hits = np.arange(100) % 7 + 1  # voxel i gets hits[i] points
    vmap.integrate(np.repeat(pts, hits, axis=0), np.ones((hits.sum(), 2)))
    vmap.integrate([[500.5, 0.5, 0.5]], np.ones((1, 2)))
    assert len(vmap) == 80  # evicted down to (1 - 0.2) * 100 including the new voxel
    vox = vmap.voxels()
    kept_hits = vox.hits[vox.centers_m[:, 0] < 400]
    assert kept_hits.min() >= np.sort(hits)[21]  # the 21 fewest-hit voxels went
    assert 500.5 in vox.centers_m[:, 0]
    with pytest.raises(ValueError, match="^points_world"):
        vmap.integrate(np.c_[np.arange(101) + 0.5, np.zeros(101), np.zeros(101)], np.ones((101, 2)))
    assert len(vmap) == 80  # refused batch changed nothing


def _blob(center: np.ndarray, shape: tuple[int, int, int], voxel: float) -> np.ndarray:
    ii, jj, kk = np.meshgrid(*(np.arange(n) for n in shape), indexing="ij")
    return center + (np.c_[ii.ravel(), jj.ravel(), kk.ravel()] + 0.5) * voxel


def test_hazard_instances_finds_separated_blobs() -> None:
    voxel = 0.2
    a = _blob(np.array([0.0, 0.0, 0.0]), (3, 3, 2), voxel)  # 18 voxels
    b = _blob(np.array([5.0, 5.0, 1.0]), (2, 2, 2), voxel)  # 8 voxels
    noise = _blob(np.array([-5.0, 3.0, 0.0]), (1, 1, 2), voxel)  # 2 voxels: below min_voxels
    bg = _blob(np.array([2.0, 0.0, 0.0]), (4, 4, 1), voxel)  # scored low
    pts = np.vstack([a, b, noise, bg])
    scores = np.zeros((len(pts), 2))
    scores[: len(a) + len(b) + len(noise), 0] = 0.9
    scores[len(a) : len(a) + len(b), 1] = 0.8
    vmap = SemanticVoxelMap(4, SemanticVoxelMapConfig(voxel_size_m=voxel))
    vmap.integrate(pts, np.ones((len(pts), 4)), entry_scores=scores)
    inst = vmap.hazard_instances(0, threshold=0.5, min_voxels=3)
    assert [i.n_voxels for i in inst] == [18, 8]
    assert all(isinstance(i, HazardInstance) and i.entry_index == 0 for i in inst)
    np.testing.assert_allclose(inst[0].centroid_m, a.mean(axis=0))
    assert inst[0].score == pytest.approx(0.9)
    both = vmap.hazard_instances(None, threshold=0.5, min_voxels=3)
    assert [(i.entry_index, i.n_voxels) for i in both] == [(0, 18), (0, 8), (1, 8)]
    assert len(vmap.voxels_matching(0, 0.5)) == 28
    # a diagonal neighbour joins under 26- but not 6-connectivity
    vmap.integrate([[0.6 + 0.1, 0.6 + 0.1, 0.4 + 0.1]], np.ones((1, 4)), entry_scores=[[0.9, 0]])
    assert [i.n_voxels for i in vmap.hazard_instances(0, 0.5, 3, connectivity=26)] == [19, 8]
    assert [i.n_voxels for i in vmap.hazard_instances(0, 0.5, 3, connectivity=6)] == [18, 8]
    with pytest.raises(ValueError, match="^connectivity"):
        vmap.hazard_instances(0, connectivity=8)
    with pytest.raises(ValueError, match="^entry_index"):
        vmap.hazard_instances(2)


def test_query_text_embedding_returns_similar_voxels() -> None:
    e = np.eye(4)
    pts = np.array([[0.1, 0.1, 0.1], [1.1, 0.1, 0.1], [2.1, 0.1, 0.1]])
    vmap = SemanticVoxelMap(4, SemanticVoxelMapConfig(voxel_size_m=0.2))
    vmap.integrate(pts, np.array([e[0], e[1], (e[0] + e[1]) / np.sqrt(2)]))
    hits = vmap.query_text_embedding(2.0 * e[0], threshold=0.6)
    np.testing.assert_allclose(hits.centers_m[:, 0], [0.1, 2.1])
    np.testing.assert_allclose(hits.scores, [1.0, np.sqrt(0.5)], atol=1e-3)
    with pytest.raises(ValueError, match="^embedding"):
        vmap.query_text_embedding(np.zeros(4))


def test_score_columns_grow_and_follow_library_removal() -> None:
    vmap = SemanticVoxelMap(2, SemanticVoxelMapConfig(voxel_size_m=1.0))
    vmap.integrate([[0.5, 0.5, 0.5]], [[1.0, 0.0]], entry_scores=[[0.7]])
    vmap.integrate([[1.5, 0.5, 0.5]], [[1.0, 0.0]], entry_scores=[[0.1, 0.9, 0.3]])
    assert vmap.num_entries == 3
    s = vmap.voxels().scores
    np.testing.assert_allclose(s[0], [0.7, np.nan, np.nan])  # not scored for new entries
    np.testing.assert_allclose(s[1], [0.1, 0.9, 0.3], atol=1e-7)
    vmap.remove_entry(0)
    np.testing.assert_allclose(vmap.voxels().scores, [[np.nan, np.nan], [0.9, 0.3]], atol=1e-7)
    assert vmap.voxels_matching(0, 0.5).shape == (1, 3)


def test_save_load_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    cfg = SemanticVoxelMapConfig(voxel_size_m=0.25, max_voxels=5000, score_reduction="mean")
    vmap = SemanticVoxelMap(D, cfg)
    pts, feats, w, s = _random_batch(rng, 800)
    vmap.integrate(pts, feats, weights=w, entry_scores=s, stamp=4.0)
    back = SemanticVoxelMap.load(vmap.save(tmp_path / "map.npz"))
    assert back.config == cfg and back.embedding_dim == D and back.num_entries == K
    for a, b in zip(vmap.voxels(), back.voxels(), strict=True):
        np.testing.assert_array_equal(a, b)
    pts2, feats2, w2, s2 = _random_batch(rng, 300)  # both keep integrating identically
    for m in (vmap, back):
        m.integrate(pts2, feats2, weights=w2, entry_scores=s2)
    for a, b in zip(vmap.voxels(), back.voxels(), strict=True):
        np.testing.assert_array_equal(a, b)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="^path"):
        SemanticVoxelMap.load(tmp_path / "bad.npz")


def test_nbytes_grows_with_voxels_and_len_counts_them() -> None:
    vmap = SemanticVoxelMap(384, SemanticVoxelMapConfig(voxel_size_m=0.2), num_entries=8)
    assert len(vmap) == 0 and vmap.bytes_per_voxel == 384 * 2 + 8 + 4 + 8 + 8 + 1 + 32 + 16
    before = vmap.nbytes
    pts = np.random.default_rng(4).uniform(0, 20, size=(5000, 3))
    vmap.integrate(pts, np.ones((5000, 384), np.float32))
    assert len(vmap) == len(np.unique(np.floor(pts / 0.2), axis=0))
    assert vmap.nbytes > before and vmap.nbytes >= len(vmap) * vmap.bytes_per_voxel


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"points_world": np.zeros((5, 2))}, "points_world"),
        ({"points_world": np.full((5, 3), np.nan)}, "points_world"),
        ({"points_world": np.full((5, 3), 1e9)}, "points_world"),
        ({"features": np.zeros((5, 3))}, "features"),
        ({"features": np.zeros((4, 4))}, "features"),
        ({"features": np.full((5, 4), np.inf)}, "features"),
        ({"weights": np.zeros(5)}, "weights"),
        ({"weights": np.ones(4)}, "weights"),
        ({"entry_scores": np.ones((4, 2))}, "entry_scores"),
        ({"entry_scores": np.full((5, 2), np.nan)}, "entry_scores"),
        ({"stamp": np.nan}, "stamp"),
        ({"feature_index": np.array([0, 1, 2, 3, 9])}, "feature_index"),
        ({"feature_index": np.zeros(5)}, "feature_index"),
    ],
)
def test_bad_integrate_inputs_raise_naming_the_argument(kwargs: dict, name: str) -> None:
    vmap = SemanticVoxelMap(4, SemanticVoxelMapConfig())
    args = {"points_world": np.zeros((5, 3)), "features": np.ones((5, 4))}
    args.update(kwargs)
    with pytest.raises(ValueError, match=f"^{name}"):
        vmap.integrate(**args)
    assert len(vmap) == 0 and vmap.num_entries == 0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"voxel_size_m": 0.0}, "voxel_size_m"),
        ({"max_voxels": 0}, "max_voxels"),
        ({"eviction": "random"}, "eviction"),
        ({"feature_dtype": "float64"}, "feature_dtype"),
        ({"score_reduction": "min"}, "score_reduction"),
        ({"evict_fraction": 1.0}, "evict_fraction"),
    ],
)
def test_bad_config_raises_naming_the_field(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=f"^{name}"):
        SemanticVoxelMapConfig(**kwargs)


def test_exclusive_instances_give_each_voxel_to_its_best_entry() -> None:
    voxel = 0.2
    fan = _blob(np.array([0.0, 0.0, 1.0]), (3, 3, 3), voxel)  # 27 voxels
    scores = np.zeros((len(fan), 3))
    scores[:, 0], scores[:, 1], scores[:, 2] = 0.8, 0.9, 0.7  # three similar "fan" entries
    scores[:5, 0] = 0.95  # a corner the first entry matches best
    vmap = SemanticVoxelMap(4, SemanticVoxelMapConfig(voxel_size_m=voxel))
    vmap.integrate(fan, np.ones((len(fan), 4)), entry_scores=scores)
    stacked = vmap.hazard_instances(None, threshold=0.6, min_voxels=3)
    assert [(i.entry_index, i.n_voxels) for i in stacked] == [(0, 27), (1, 27), (2, 27)]
    own = vmap.hazard_instances(None, threshold=0.6, min_voxels=3, exclusive=True)
    assert sum(i.n_voxels for i in own) == 27  # one object, counted once
    assert sorted((i.entry_index, i.n_voxels) for i in own) == [(0, 5), (1, 22)]
    # a single entry's query is unaffected by the flag when it is the only column
    single = SemanticVoxelMap(4, SemanticVoxelMapConfig(voxel_size_m=voxel))
    single.integrate(fan, np.ones((len(fan), 4)), entry_scores=scores[:, :1])
    assert [i.n_voxels for i in single.hazard_instances(None, 0.6, 3, exclusive=True)] == [27]
