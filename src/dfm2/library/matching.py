"""Vectorised cosine top-k between query embeddings and a stacked library matrix."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import as_float_array


def unit_queries(
    query_embeddings: ArrayLike, embedding_dim: int, name: str = "query_embeddings"
) -> NDArray[np.float32]:
    """(Q, D) float32 unit rows from (Q, D) or a single (D,) query; zero rows refused."""
    q = as_float_array(query_embeddings, name)
    if q.ndim == 1:
        q = q[None, :]
    q = as_float_array(q, name, ndim=2, last_dim=embedding_dim)
    norms = np.linalg.norm(q, axis=1, keepdims=True)
    if np.any(norms == 0.0):
        bad = np.flatnonzero(norms[:, 0] == 0.0).tolist()
        raise ValueError(f"{name}: rows {bad} have zero norm")
    return (q / norms).astype(np.float32)


def cosine_top_k(
    queries: NDArray[np.float32],
    matrix: NDArray[np.float32],
    k: int,
    candidates: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.intp], NDArray[np.float32]]:
    """Top-k rows of ``matrix`` per query by dot product, best first.

    Parameters
    ----------
    queries: (Q, D) unit query embeddings.
    matrix: (K, D) unit library embeddings.
    k: number of hits wanted (>= 1).
    candidates: optional (K,) mask; rows where it is False are never returned.

    Returns
    -------
    (Q, k') row indices into ``matrix`` and their (Q, k') cosine similarities, sorted
    descending (ties among the hits by row index), with k' = min(k, number of candidate rows).
    One (Q, D)·(D, K) product and one ``argpartition``; no loop over entries.
    """
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise ValueError(f"k: must be a positive int, got {k!r}")
    n_q, n_rows = queries.shape[0], matrix.shape[0]
    sims = queries @ matrix.T  # (Q, K)
    n_valid = n_rows
    if candidates is not None:
        sims[:, ~candidates] = -np.inf
        n_valid = int(np.count_nonzero(candidates))
    kk = min(int(k), n_valid)
    if kk == 0:
        return np.empty((n_q, 0), dtype=np.intp), np.empty((n_q, 0), dtype=np.float32)
    if kk < n_rows:
        cand = np.argpartition(-sims, kk - 1, axis=1)[:, :kk]
        cand.sort(axis=1)  # row-index order, so the stable sort breaks ties by index
    else:
        cand = np.broadcast_to(np.arange(n_rows), sims.shape)
    cand_sims = np.take_along_axis(sims, cand, axis=1)
    order = np.argsort(-cand_sims, axis=1, kind="stable")
    return np.take_along_axis(cand, order, axis=1), np.take_along_axis(cand_sims, order, axis=1)
