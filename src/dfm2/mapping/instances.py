"""Hazard instances: connected components of matched voxels (paper §IV-A, §IV-D).

A danger-library entry can match several separate objects (two fans down one
aisle); each connected blob of matched voxels is one :class:`HazardInstance`, the
voxel set V whose centres c_j carry a transferred disturbance field.

Components are found without a dense grid (matched voxels may be far apart):
neighbour pairs come from ``scipy.spatial.cKDTree.query_pairs`` on the integer
voxel indices (Chebyshev distance 1 for 26-connectivity, Manhattan distance 1 for
6, both ≤ 1 and Manhattan ≤ 2 for 18) and ``scipy.sparse.csgraph.connected_components``
labels them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

CONNECTIVITIES = (6, 18, 26)


@dataclass(frozen=True)
class HazardInstance:
    """One connected blob of voxels matching a danger-library entry.

    entry_index: column (library row) the voxels matched.
    centers_m: (V, 3) voxel centres, world ENU [m].
    score: mean of the voxels' scores for that entry.
    label: optional name (e.g. the library entry id), set by the caller.
    voxel_scores: (V,) per-voxel scores, same order as ``centers_m``.
    """

    entry_index: int
    centers_m: NDArray[np.float64]
    score: float
    label: str | None = None
    voxel_scores: NDArray[np.float32] | None = None

    @property
    def n_voxels(self) -> int:
        return int(self.centers_m.shape[0])

    @property
    def centroid_m(self) -> NDArray[np.float64]:
        """(3,) mean voxel centre [m]."""
        return self.centers_m.mean(axis=0)


def check_connectivity(connectivity: int) -> int:
    if connectivity not in CONNECTIVITIES:
        raise ValueError(f"connectivity: must be one of {CONNECTIVITIES}, got {connectivity!r}")
    return int(connectivity)


def voxel_components(ijk: NDArray[np.int64], connectivity: int = 26) -> NDArray[np.int32]:
    """(M,) component label of each of M voxels given as (M, 3) integer indices."""
    m = ijk.shape[0]
    if m == 0:
        return np.zeros(0, np.int32)
    conn = check_connectivity(connectivity)
    pts = ijk.astype(np.float64)
    tree = cKDTree(pts)
    if conn == 6:
        pairs = tree.query_pairs(1.0 + 1e-6, p=1, output_type="ndarray")
    else:
        pairs = tree.query_pairs(1.0 + 1e-6, p=np.inf, output_type="ndarray")
        if conn == 18:
            pairs = pairs[np.abs(ijk[pairs[:, 0]] - ijk[pairs[:, 1]]).sum(axis=1) <= 2]
    graph = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    _, labels = connected_components(graph, directed=False)
    return labels.astype(np.int32)


def split_instances(
    entry_index: int,
    ijk: NDArray[np.int64],
    centers_m: NDArray[np.float64],
    scores: NDArray[np.float32],
    min_voxels: int,
    connectivity: int,
) -> list[HazardInstance]:
    """Instances of one entry from its M matched voxels, largest first (ties: lowest
    first voxel). The loop runs over kept instances, not voxels."""
    labels = voxel_components(ijk, connectivity)
    if labels.size == 0:
        return []
    sizes = np.bincount(labels)
    order = np.argsort(labels, kind="stable")
    bounds = np.r_[0, np.cumsum(sizes)]
    kept = np.flatnonzero(sizes >= min_voxels)
    kept = kept[np.argsort(-sizes[kept], kind="stable")]
    out = []
    for c in kept:
        idx = order[bounds[c] : bounds[c + 1]]
        s = scores[idx]
        out.append(HazardInstance(int(entry_index), centers_m[idx], float(s.mean()), None, s))
    return out
