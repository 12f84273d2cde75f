"""Validation and per-voxel reduction of one integration batch of the semantic map.

Everything here is vectorised over points: the batch is grouped by voxel key with
one argsort (:func:`dfm2.mapping.voxel_keys.group_keys`); feature sums are one
sparse-matrix product, weights and scores ``np.add.reduceat`` /
``np.maximum.reduceat`` over the sorted groups.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import csr_matrix

from dfm2._checks import as_float_array, as_points
from dfm2.mapping.voxel_keys import KeyGroups, group_keys, pack_keys, voxel_coords


@dataclass(frozen=True)
class PreparedBatch:
    """A validated batch reduced per voxel (G voxels, N points, K' score columns).

    groups: points grouped by voxel key. w_sorted: (N,) weights in group order.
    batch_w: (G,) summed weights. feature_sums: (G, D) Σ wᵢ fᵢ (float32 or float64).
    scores_sorted: (N, K') entry scores in group order, or None. stamp: update stamp.
    """

    groups: KeyGroups
    w_sorted: NDArray[np.float64]
    batch_w: NDArray[np.float64]
    feature_sums: NDArray[np.floating]
    scores_sorted: NDArray[np.float64] | None
    stamp: float

    @property
    def n_points(self) -> int:
        return int(self.w_sorted.size)

    @property
    def n_score_columns(self) -> int:
        return 0 if self.scores_sorted is None else int(self.scores_sorted.shape[1])


def _check_features(features: ArrayLike, dim: int) -> np.ndarray:
    F = np.asarray(features)
    if not np.issubdtype(F.dtype, np.floating):
        F = as_float_array(F, "features")
    if F.ndim != 2 or F.shape[1] != dim:
        raise ValueError(f"features: expected (N, {dim}) or (P, {dim}) floats, got {F.shape}")
    return F


def _check_index(feature_index: ArrayLike | None, n: int, n_rows: int) -> np.ndarray | None:
    if feature_index is None:
        return None
    idx = np.asarray(feature_index)
    if idx.shape != (n,) or not (np.issubdtype(idx.dtype, np.integer) or n == 0):
        raise ValueError(f"feature_index: expected ({n},) integer, got {idx.shape} {idx.dtype}")
    if n and (idx.min() < 0 or idx.max() >= n_rows):
        raise ValueError(f"feature_index: values must be in [0, {n_rows})")
    return idx.astype(np.int64, copy=False)


def feature_sums(
    F: np.ndarray, idx: np.ndarray | None, g: KeyGroups, w_s: np.ndarray
) -> NDArray[np.float64]:
    """(G, D) Σ wᵢ fᵢ per voxel group, as one sparse (G, rows) @ (rows, D) product
    in the features' precision (float64 input: float64, else float32).

    The sparse matrix holds each point's weight at (its voxel, its feature row);
    duplicates — many pixels of one patch in one voxel — are summed when it is
    built, so the D-wide work is per distinct (voxel, row) pair, not per point.
    (``np.add.reduceat`` along axis 0 of an (N, D) array is ~100x slower.)
    """
    rows = g.order if idx is None else idx[g.order]
    if F.dtype != np.float64:  # float32 products (float16 tables are widened first)
        F = F.astype(np.float32, copy=False)
    w = w_s.astype(F.dtype, copy=False)
    S = csr_matrix((w, (g.group_of_sorted, rows)), shape=(g.keys.size, F.shape[0]))
    return np.asarray(S @ F)


def prepare_batch(
    points_world: ArrayLike,
    features: ArrayLike,
    weights: ArrayLike | None,
    entry_scores: ArrayLike | None,
    feature_index: ArrayLike | None,
    stamp: float,
    *,
    dim: int,
    voxel_size_m: float,
    max_voxels: int,
) -> PreparedBatch:
    """Validate one batch (``ValueError`` naming the argument) and reduce it per voxel."""
    P = as_points(points_world, "points_world", min_rows=0)
    n = P.shape[0]
    F = _check_features(features, dim)
    idx = _check_index(feature_index, n, F.shape[0])
    if idx is None and F.shape[0] != n:
        raise ValueError(f"features: has {F.shape[0]} rows but points_world has {n}")
    w = np.ones(n) if weights is None else as_float_array(weights, "weights", ndim=1)
    if w.shape != (n,) or (n and w.min() <= 0):
        raise ValueError(f"weights: expected ({n},) finite values > 0, got shape {w.shape}")
    S = None
    if entry_scores is not None:
        S = np.asarray(entry_scores)
        if not np.issubdtype(S.dtype, np.floating) or S.ndim != 2 or S.shape[0] != n:
            raise ValueError(f"entry_scores: expected ({n}, K) floats, got {S.shape} {S.dtype}")
        if not np.all(np.isfinite(S)):
            raise ValueError("entry_scores: contains non-finite values")
    st = float(stamp)
    if not np.isfinite(st):
        raise ValueError(f"stamp: must be finite, got {stamp!r}")
    g = group_keys(pack_keys(voxel_coords(P, voxel_size_m, "points_world")))
    if g.keys.size > max_voxels:
        raise ValueError(f"points_world: spans {g.keys.size} voxels > max_voxels={max_voxels}")
    w_s = w[g.order]
    batch_w = np.add.reduceat(w_s, g.starts) if n else np.zeros(0)
    with np.errstate(invalid="ignore", over="ignore"):
        fsum = feature_sums(F, idx, g, w_s) if n else np.zeros((0, dim))
    if not np.all(np.isfinite(fsum)):  # a NaN / inf row used by a point poisons its sum
        raise ValueError("features: rows used by these points contain non-finite values")
    S_sorted = None if S is None else S[g.order]
    return PreparedBatch(g, w_s, batch_w, fsum, S_sorted, st)


def update_scores(
    scores: np.ndarray,
    score_weight: np.ndarray | None,
    rows: NDArray[np.int64],
    batch: PreparedBatch,
) -> None:
    """Fold the batch's entry scores into ``scores[rows, :K']`` in place.

    ``score_weight`` None: running max (NaN = unscored is ignored by ``fmax``);
    else the weighted running mean, ``score_weight`` holding each (voxel, entry)
    weight so far.
    """
    S = batch.scores_sorted
    if S is None or S.shape[1] == 0 or rows.size == 0:
        return
    kp, starts = S.shape[1], batch.groups.starts
    cur = scores[rows, :kp]
    if score_weight is None:
        scores[rows, :kp] = np.fmax(cur, np.maximum.reduceat(S, starts, axis=0))
        return
    sw = score_weight[rows, :kp].astype(np.float64)
    bsum = np.add.reduceat(S * batch.w_sorted[:, None], starts, axis=0)
    total = sw + batch.batch_w[:, None]
    scores[rows, :kp] = (sw * np.nan_to_num(cur, nan=0.0) + bsum) / total
    score_weight[rows, :kp] = total
