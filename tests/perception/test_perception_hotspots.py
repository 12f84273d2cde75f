"""hotspot_search against a brute-force loop, K = 0, per-entry thresholds, upsampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dfm2.perception import DenseFeatures, HotspotConfig, HotspotResult, hotspot_search


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _features(h: int, w: int, D: int, stride: int, image_shape=None, seed: int = 0):
    rng = np.random.default_rng(seed)
    feats = _unit(rng.standard_normal((h, w, D))).astype(np.float32)
    return DenseFeatures(feats, stride, image_shape or (h * stride, w * stride))


def _brute_force(features: DenseFeatures, lib: np.ndarray, thr: np.ndarray, out_shape):
    """Per-entry, per-cell, per-pixel loops (the definition hotspot_search vectorises)."""
    F = features.features
    h, w, _ = F.shape
    K = lib.shape[0]
    H_img, W_img = features.image_shape
    s = features.stride_px
    sim = np.zeros((K, h, w))
    for k in range(K):
        for i in range(h):
            for j in range(w):
                a, b = F[i, j].astype(np.float64), lib[k]
                sim[k, i, j] = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))

    def cell(p: int, n_out: int, n_img: int, n_cells: int) -> int:
        y = (p + 0.5) * n_img / n_out
        idx = y / s if n_cells == math.ceil(n_img / s) else y * n_cells / n_img
        return min(max(math.floor(idx), 0), n_cells - 1)

    Ho, Wo = out_shape
    masks = np.zeros((K, Ho, Wo), bool)
    best_entry = np.full((Ho, Wo), -1)
    best_sim = np.full((Ho, Wo), -1.0)
    for r in range(Ho):
        for c in range(Wo):
            i, j = cell(r, Ho, H_img, h), cell(c, Wo, W_img, w)
            best, best_val = -1, -np.inf
            for k in range(K):
                masks[k, r, c] = sim[k, i, j] >= thr[k]
                if masks[k, r, c] and sim[k, i, j] > best_val:
                    best, best_val = k, sim[k, i, j]
            best_entry[r, c] = best
            if best >= 0:
                best_sim[r, c] = best_val
            elif K:
                best_sim[r, c] = sim[:, i, j].max()
    return sim, masks, best_entry, best_sim


@pytest.mark.parametrize(
    ("h", "w", "stride", "image_shape", "out_shape"),
    [
        (4, 5, 8, None, None),  # divisible
        (5, 7, 8, (37, 50), None),  # partial last cells
        (4, 4, 16, (100, 90), (50, 45)),  # grid not a stride tiling: cells spread evenly
        (4, 4, 25, (100, 90), (50, 45)),  # stride tiling with a partial last column, downsampled
        (3, 4, 8, (24, 32), (53, 71)),  # odd upsampling
    ],
)
def test_matches_brute_force(h, w, stride, image_shape, out_shape) -> None:
    feats = _features(h, w, 6, stride, image_shape)
    rng = np.random.default_rng(1)
    lib = rng.standard_normal((5, 6)) * rng.uniform(0.5, 3.0, (5, 1))  # not unit rows
    thr = np.array([0.1, 0.3, -0.2, 0.5, 0.0])
    res = hotspot_search(feats, lib, thresholds=thr, output_shape=out_shape)
    out_shape = out_shape or feats.image_shape
    sim, masks, best_entry, best_sim = _brute_force(feats, lib, thr, out_shape)
    assert isinstance(res, HotspotResult)
    assert res.similarity.dtype == np.float32 and res.similarity.shape == (5, h, w)
    assert res.masks.dtype == np.bool_ and res.masks.shape == (5, *out_shape)
    assert res.best_entry.dtype == np.int32 and res.best_similarity.dtype == np.float32
    np.testing.assert_allclose(res.similarity, sim, atol=1e-5)
    np.testing.assert_array_equal(res.masks, masks)
    np.testing.assert_array_equal(res.best_entry, best_entry)
    np.testing.assert_allclose(res.best_similarity, best_sim, atol=1e-5)
    assert res.masks.any() and not res.masks.all()
    np.testing.assert_array_equal(res.any_mask, res.masks.any(axis=0))


def test_empty_library() -> None:
    feats = _features(3, 4, 6, 8)
    for lib in (np.zeros((0, 6)), np.zeros((0,)), []):
        res = hotspot_search(feats, lib)
        assert res.similarity.shape == (0, 3, 4) and res.masks.shape == (0, 24, 32)
        assert res.best_entry.shape == (24, 32) and np.all(res.best_entry == -1)
        assert res.best_similarity.shape == (24, 32) and np.all(res.best_similarity == -1.0)
        assert res.thresholds.shape == (0,)


def test_per_entry_thresholds_and_default() -> None:
    feats = _features(4, 4, 6, 8)
    lib = feats.features[[0, 3], [0, 2]]  # two entries equal to two cells
    res = hotspot_search(feats, lib, thresholds=np.array([0.99, 1.01]))
    assert res.masks[0].any() and not res.masks[1].any()
    assert res.masks[0, :8, :8].all()
    default = hotspot_search(feats, lib)
    np.testing.assert_array_equal(default.thresholds, np.float32(0.6))
    grid = default.similarity >= 0.6
    np.testing.assert_array_equal(default.masks, grid.repeat(8, axis=1).repeat(8, axis=2))
    stricter = hotspot_search(feats, lib, config=HotspotConfig(threshold=0.99))
    assert stricter.masks.sum() <= default.masks.sum()


def test_best_entry_prefers_the_most_similar_matching_entry() -> None:
    a, b = np.eye(3)[0], np.eye(3)[1]
    grid = np.stack([_unit(a + 0.2 * b), _unit(b + 0.2 * a), np.eye(3)[2]])[None]  # (1, 3, 3)
    feats = DenseFeatures(grid.astype(np.float32), 2, (2, 6))
    res = hotspot_search(feats, np.stack([a, b]), thresholds=0.1)
    np.testing.assert_array_equal(res.best_entry, [[0, 0, 1, 1, -1, -1]] * 2)
    assert res.masks[:, 0, :4].all()  # both entries match the first two cells
    np.testing.assert_allclose(res.best_similarity[0, 4], 0.0, atol=1e-6)


def test_nearest_upsampling_repeats_cells() -> None:
    feats = _features(3, 4, 6, 8)
    lib = np.random.default_rng(2).standard_normal((2, 6))
    res = hotspot_search(feats, lib, thresholds=0.0)
    grid = res.similarity >= 0.0
    np.testing.assert_array_equal(res.masks, grid.repeat(8, axis=1).repeat(8, axis=2))
    small = hotspot_search(feats, lib, thresholds=0.0, output_shape=(3, 4))
    np.testing.assert_array_equal(small.masks, grid)
    big = hotspot_search(feats, lib, thresholds=0.0, output_shape=(48, 64))
    np.testing.assert_array_equal(big.masks, grid.repeat(16, axis=1).repeat(16, axis=2))


def test_errors_name_the_argument() -> None:
    feats = _features(3, 4, 6, 8)
    with pytest.raises(ValueError, match="library_embeddings"):
        hotspot_search(feats, np.ones((2, 5)))
    with pytest.raises(ValueError, match="library_embeddings"):
        hotspot_search(feats, np.zeros((2, 6)))
    with pytest.raises(ValueError, match="thresholds"):
        hotspot_search(feats, np.ones((2, 6)), thresholds=np.ones(3))
    with pytest.raises(ValueError, match="output_shape"):
        hotspot_search(feats, np.ones((2, 6)), output_shape=(0, 4))
    with pytest.raises(ValueError, match="features"):
        hotspot_search(feats.features, np.ones((2, 6)))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="threshold"):
        HotspotConfig(threshold=1.5)
    with pytest.raises(ValueError, match="upsample"):
        HotspotConfig(upsample="bilinear")
