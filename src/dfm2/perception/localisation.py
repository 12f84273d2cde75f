"""Cause localisation (paper §IV-C, Eq. 2): from the reasoner's words to voxels.

Given the text embedding E_t of the reasoner's cause description and the dense
features E_p of the event's keyframes:

    s_p = sim(E_t, E_p),        e = Σ_{p ∈ P} s_p E_p / Σ_{p ∈ P} s_p,

with P the pixels whose similarity passes ``similarity_threshold`` (> 0). Eq. 2 is
a weighted *average*, so its weights must be non-negative: summing over every
pixel would let the many unrelated pixels with negative similarity pull e away
from the cause. Restricting to P keeps the weights positive and e grounded in
what the description names. e is L2-normalised and becomes the danger-library
embedding used for re-identification.

Cause voxels V: the pixels of P are back-projected with depth, voxelized and
grouped into connected clusters (voxels within one voxel diagonal); the cluster
nearest to where the event began is the cause, among the clusters of at least
``min_voxels`` that hold at least ``min_cluster_share`` of the largest cluster's
back-projected pixels — other matches (a second fan down the aisle) are left for
the fast loop to re-identify later, and slivers (an object's features bled onto the
floor in front of it at patch resolution) are not mistaken for the object.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from dfm2._checks import check_number_fields
from dfm2.monitor.buffer import Frame
from dfm2.perception.backprojection import backproject
from dfm2.perception.base import DenseFeatures


@dataclass(frozen=True)
class LocalisationConfig:
    """Settings of :func:`localise_cause`.

    similarity_threshold: pixels with s_p below this are not the cause.
    voxel_size_m: edge of the cause voxels.
    min_voxels: smallest cluster accepted as a cause.
    max_range_m: depth beyond this is ignored.
    min_cluster_share: a cluster with fewer than this share of the largest cluster's
        back-projected pixels is not a cause (0: every cluster of min_voxels is).
    """

    similarity_threshold: float = 0.5
    voxel_size_m: float = 0.2
    min_voxels: int = 2
    max_range_m: float = 12.0
    min_cluster_share: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 < self.similarity_threshold < 1.0:
            raise ValueError(
                f"similarity_threshold: must be in (0, 1), got {self.similarity_threshold}"
            )
        check_number_fields(self, ("voxel_size_m", "max_range_m"), strict=True)
        check_number_fields(self, ("min_cluster_share",), high=1)


@dataclass(frozen=True)
class CauseLocalisation:
    """Result of :func:`localise_cause`.

    embedding: (D,) weighted cause embedding e (unit norm), zeros if nothing matched.
    voxel_centers_m: (V, 3) centres of the chosen cluster [m, world].
    n_pixels: feature cells in P over all keyframes; mean_similarity: their mean s_p.
    n_clusters: clusters found; ok: a cluster was found.
    """

    embedding: NDArray[np.float32]
    voxel_centers_m: NDArray[np.float64]
    n_pixels: int
    mean_similarity: float
    n_clusters: int

    @property
    def ok(self) -> bool:
        """Whether a cause cluster was found."""
        return len(self.voxel_centers_m) > 0


def localise_cause(
    description_embedding: NDArray[np.float32],
    keyframes: Sequence[tuple[DenseFeatures, Frame]],
    event_position_m: NDArray[np.float64],
    config: LocalisationConfig | None = None,
) -> CauseLocalisation:
    """Weighted cause embedding (Eq. 2) and cause voxels nearest the event.

    description_embedding: (D,) text embedding of the cause; keyframes: (features,
    frame) pairs — features at patch resolution, frame for depth, K and pose;
    event_position_m: (3,) where the breach began [m, world].
    """
    cfg = config or LocalisationConfig()
    e_t = np.asarray(description_embedding, dtype=np.float32).reshape(-1)
    norm = float(np.linalg.norm(e_t))
    if not np.isfinite(norm) or norm == 0:
        raise ValueError("description_embedding: must be a finite, non-zero vector")
    e_t = e_t / norm
    event = np.asarray(event_position_m, dtype=float).reshape(3)
    weighted = np.zeros_like(e_t, dtype=np.float64)
    total_w, n_cells = 0.0, 0
    points = []
    for feats, frame in keyframes:
        f = feats.features
        if f.shape[-1] != e_t.shape[0]:
            raise ValueError(
                f"keyframes: feature dim {f.shape[-1]} != description dim {e_t.shape[0]}"
            )
        s = f @ e_t  # (h, w)
        hot = s >= cfg.similarity_threshold
        w = s[hot].astype(np.float64)
        weighted += w @ f[hot].astype(np.float64)
        total_w += float(w.sum())
        n_cells += int(hot.sum())
        if hot.any():
            mask = _upsample(hot, feats.stride_px, frame.depth_m.shape)
            bp = backproject(
                frame.depth_m, frame.K, frame.T_world_cam, mask=mask, max_range_m=cfg.max_range_m
            )
            points.append(bp.points_world)
    dim = e_t.shape[0]
    if total_w == 0.0:
        return CauseLocalisation(np.zeros(dim, np.float32), np.zeros((0, 3)), 0, 0.0, 0)
    e = weighted / np.linalg.norm(weighted)
    pts = np.concatenate(points) if points else np.zeros((0, 3))
    centers, n_clusters = _nearest_cluster(pts, event, cfg)
    return CauseLocalisation(
        e.astype(np.float32), centers, n_cells, total_w / max(n_cells, 1), n_clusters
    )


def _upsample(hot: NDArray[np.bool_], stride: int, shape: tuple[int, ...]) -> NDArray[np.bool_]:
    """Nearest-neighbour upsampling of a patch mask (h, w) to image shape (H, W)."""
    rows = np.minimum(np.arange(shape[0]) // stride, hot.shape[0] - 1)
    cols = np.minimum(np.arange(shape[1]) // stride, hot.shape[1] - 1)
    return hot[rows[:, None], cols[None, :]]


def _nearest_cluster(
    points: NDArray[np.float64], event: NDArray[np.float64], cfg: LocalisationConfig
) -> tuple[NDArray[np.float64], int]:
    if len(points) == 0:
        return np.zeros((0, 3)), 0
    keys = np.floor(points / cfg.voxel_size_m).astype(np.int64)
    voxels, point_voxel = np.unique(keys, axis=0, return_inverse=True)
    centers = (voxels + 0.5) * cfg.voxel_size_m
    pairs = cKDTree(voxels).query_pairs(r=np.sqrt(3.0) + 1e-6, output_type="ndarray")
    n = len(voxels)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    n_labels, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels, minlength=n_labels)
    pixels = np.bincount(labels[point_voxel.reshape(-1)], minlength=n_labels)
    eligible = sizes >= cfg.min_voxels
    if eligible.any():
        eligible &= pixels >= cfg.min_cluster_share * pixels[eligible].max()
    dist = np.linalg.norm(centers - event, axis=1)
    best_label, best_dist = -1, np.inf
    for lab in np.flatnonzero(eligible):
        d = float(dist[labels == lab].min())
        if d < best_dist:
            best_label, best_dist = int(lab), d
    if best_label < 0:
        return np.zeros((0, 3)), int(n_labels)
    return centers[labels == best_label], int(n_labels)
