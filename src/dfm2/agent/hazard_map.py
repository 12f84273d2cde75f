"""Hotspots → semantic voxels → tracked hazard instances (paper §IV-A, the fast loop).

:class:`HazardVoxelMap` wraps a :class:`~dfm2.mapping.SemanticVoxelMap` for one set
of query embeddings (the danger library's entries for the DFM2 methods, the listed
hazards' text embeddings for the pro-active baselines; column k = embedding row k).
Per encoded frame, :meth:`HazardVoxelMap.integrate` runs the hotspot search at patch
resolution, back-projects the hot pixels (every ``semantic_pixel_stride``-th, only those on
their cell's nearest substantial surface: :func:`cell_consistent_depth`) and folds them into
the map with their per-entry similarities. :meth:`HazardVoxelMap.refresh`
splits the matched voxels into connected instances (each voxel goes to the entry it scores
highest for, so three similar "fan" entries give one fan one instance, not three
stacked fields) and keeps them as
:class:`InstanceTrack` s: an instance of the same entry within ``track_radius_m`` of a
track of the last refresh continues that track (same ``track_id``), so caches keyed
by track (transferred fields, online samples) survive the instance growing as more
of the object comes into view. Its settings are the agent's
:class:`~dfm2.agent.stage_configs.PerceptionConfig` (voxel size, match threshold,
stride, range, smallest instance, track radius).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2.agent.stage_configs import PerceptionConfig
from dfm2.mapping import SemanticVoxelMap, SemanticVoxelMapConfig
from dfm2.monitor.buffer import Frame
from dfm2.perception import DenseFeatures, hotspot_search
from dfm2.perception.backprojection import backproject, patch_index

FloatArray = NDArray[np.float64]


def cell_consistent_depth(
    depth_m: NDArray[np.floating],
    stride_px: int,
    tol_m: float = 0.25,
    rel_tol: float = 0.1,
    surface_quantile: float = 0.25,
) -> NDArray[np.float32]:
    """(H, W) depth with NaN where a pixel is off its feature cell's reference
    surface by more than max(tol_m, rel_tol · reference) (invalid depths count as
    +inf). The reference is the cell's ``surface_quantile`` depth: the nearest
    surface that covers at least that fraction of the cell.

    A feature cell on an object's silhouette mixes the object with whatever lies
    behind it; its similarity is the object's (a cell ~40 % fan, 60 % rack is still
    "fan" at a 0.6 threshold), but back-projecting *all* its pixels smears the
    background into the map — at a grazing angle along a rack face by metres.
    Objects stand in front of their background, so keeping the cell's nearest
    substantial surface keeps what made the cell hot (measured on the demo aisle:
    with the cell median instead, a second fan's hotspots smeared 1–8 m along the
    rack behind it). One ``np.partition`` over (h, w, s²) cell blocks.
    """
    D = np.asarray(depth_m, dtype=np.float32)
    H, W = D.shape
    s = int(stride_px)
    h, w = -(-H // s), -(-W // s)
    pad = np.full((h * s, w * s), np.inf, dtype=np.float32)
    pad[:H, :W] = np.where(np.isfinite(D) & (D > 0), D, np.inf)
    blocks = pad.reshape(h, s, w, s).transpose(0, 2, 1, 3).reshape(h, w, s * s)
    k = min(int(surface_quantile * s * s), s * s - 1)
    ref = np.partition(blocks, k, axis=2)[:, :, k]  # (h, w)
    full = np.repeat(np.repeat(ref, s, axis=0), s, axis=1)[:H, :W]
    with np.errstate(invalid="ignore"):
        ok = np.abs(D - full) <= np.maximum(tol_m, rel_tol * full)
    return np.where(ok, D, np.nan).astype(np.float32)


@dataclass
class InstanceTrack:
    """One hazard instance followed over refreshes.

    track_id: stable id within a mission; entry_index: embedding row / map column;
    centers_m: (V, 3) current voxel centres [m, world]; score: mean voxel score;
    first_seen_s, last_seen_s: sim time of its first / latest refresh [s];
    seeded: it holds cause voxels the slow loop put in the map (the object that
    caused an event in this mission), i.e. it is not a re-identification;
    version: bumped whenever ``centers_m`` changes (for caches).
    """

    track_id: int
    entry_index: int
    centers_m: FloatArray
    score: float
    first_seen_s: float
    last_seen_s: float
    seeded: bool = False
    version: int = 0
    _centroid: tuple[FloatArray, FloatArray] | None = field(
        default=None, init=False, repr=False, compare=False
    )

    @property
    def centroid_m(self) -> FloatArray:
        """(3,) mean voxel centre [m] (kept while ``centers_m`` is the same array: the
        fast loop asks for it every step). A copy: the caller may change it."""
        kept = self._centroid
        if kept is None or kept[0] is not self.centers_m:
            kept = self._centroid = (self.centers_m, self.centers_m.mean(axis=0))
        return kept[1].copy()

    @property
    def n_voxels(self) -> int:
        return int(self.centers_m.shape[0])


class HazardVoxelMap:
    """Semantic voxels of hot pixels plus instance tracking (see module docstring)."""

    def __init__(self, embedding_dim: int, config: PerceptionConfig | None = None) -> None:
        self.embedding_dim = int(embedding_dim)
        self.config = PerceptionConfig() if config is None else config
        self.reset()

    def reset(self, num_entries: int = 0) -> None:
        """Forget every voxel and track (a new mission)."""
        cfg = SemanticVoxelMapConfig(voxel_size_m=self.config.voxel_size_m, max_voxels=200_000)
        self.map = SemanticVoxelMap(self.embedding_dim, cfg, num_entries=int(num_entries))
        self.tracks: list[InstanceTrack] = []
        self._next_id = 0
        self._seeds: list[tuple[int, FloatArray]] = []  # (column, centroid) of seeded voxels
        self._map_version = -1
        self.hot_points = 0

    @property
    def n_tracks_total(self) -> int:
        """Tracks ever started in this mission."""
        return self._next_id

    def integrate(self, features: DenseFeatures, frame: Frame, embeddings: ArrayLike) -> int:
        """Fold the hot pixels of one frame into the map; returns the number of points.

        features: (h, w, D) features of ``frame``; embeddings: (K, D) query rows
        (K = 0 does nothing). Hotspots are searched at patch resolution and each
        hot cell's pixels are back-projected every ``semantic_pixel_stride`` px.
        """
        E = np.asarray(embeddings, dtype=np.float32)
        if E.ndim != 2 or E.shape[0] == 0:
            return 0
        h, w, D = features.features.shape
        cfg = self.config
        res = hotspot_search(features, E, thresholds=cfg.match_threshold, output_shape=(h, w))
        hot_cells = res.best_entry >= 0  # (h, w)
        if not hot_cells.any():
            return 0
        H, W = frame.depth_m.shape
        s = int(features.stride_px)
        rows = np.minimum(np.arange(H) // s, h - 1)
        cols = np.minimum(np.arange(W) // s, w - 1)
        mask = hot_cells[rows[:, None], cols[None, :]]
        depth = cell_consistent_depth(frame.depth_m, s)
        bp = backproject(
            depth,
            frame.K,
            frame.T_world_cam,
            mask=mask,
            max_range_m=cfg.max_range_m,
            pixel_stride=cfg.semantic_pixel_stride,
        )
        if len(bp) == 0:
            return 0
        idx = patch_index(features, bp.pixel_rc)
        scores = res.similarity.reshape(E.shape[0], -1).T[idx].astype(np.float64)  # (N, K)
        self.map.integrate(
            bp.points_world,
            features.features.reshape(-1, D),
            entry_scores=scores,
            stamp=float(frame.t_s),
            feature_index=idx,
        )
        self.hot_points += len(bp)
        return len(bp)

    def seed(self, centers_m: ArrayLike, embedding: ArrayLike, column: int, t_s: float) -> None:
        """Put cause voxels (V, 3) [m] into the map as matching ``column`` (score 1),
        with feature ``embedding`` (D,): the localised cause becomes an instance at
        once, before the robot sees it again."""
        C = np.asarray(centers_m, dtype=float).reshape(-1, 3)
        if len(C) == 0:
            return
        k = max(int(column) + 1, self.map.num_entries)
        scores = np.full((len(C), k), -1.0)
        scores[:, int(column)] = 1.0
        feats = np.repeat(np.asarray(embedding, dtype=np.float32).reshape(1, -1), len(C), axis=0)
        self.map.integrate(C, feats, entry_scores=scores, stamp=float(t_s))
        self._seeds.append((int(column), C.mean(axis=0)))

    def refresh(self, t_s: float) -> list[InstanceTrack]:
        """Re-extract instances and update the tracks (cheap if the map is unchanged)."""
        if self.map.version == self._map_version:
            return self.tracks
        self._map_version = self.map.version
        cfg = self.config
        instances = (
            self.map.hazard_instances(
                threshold=cfg.match_threshold, min_voxels=cfg.min_instance_voxels, exclusive=True
            )
            if self.map.num_entries
            else []
        )
        old = {tr.track_id: tr for tr in self.tracks}
        new_tracks: list[InstanceTrack] = []
        for inst in instances:  # a handful of instances, not voxels
            c = inst.centroid_m
            best, best_d = None, cfg.track_radius_m
            for tr in old.values():
                if tr.entry_index == inst.entry_index:
                    d = float(np.linalg.norm(tr.centroid_m - c))
                    if d <= best_d:
                        best, best_d = tr, d
            if best is None:
                best = InstanceTrack(
                    self._next_id,
                    inst.entry_index,
                    inst.centers_m,
                    inst.score,
                    float(t_s),
                    float(t_s),
                )
                self._next_id += 1
            else:
                del old[best.track_id]
                if best.centers_m.shape != inst.centers_m.shape or not np.array_equal(
                    best.centers_m, inst.centers_m
                ):
                    best.centers_m, best.version = inst.centers_m, best.version + 1
                best.score, best.last_seen_s = inst.score, float(t_s)
            best.seeded = best.seeded or self._is_seeded(best)
            new_tracks.append(best)
        self.tracks = new_tracks
        return self.tracks

    def _is_seeded(self, track: InstanceTrack) -> bool:
        c = track.centroid_m
        return any(
            col == track.entry_index and np.linalg.norm(c - s) <= self.config.track_radius_m
            for col, s in self._seeds
        )
