"""Sparse log-odds occupancy for the planner's geometry term (paper §VI-B, DROAN-GL).

Model (OctoMap-style): each voxel (edge ``voxel_size_m``, world ENU) holds the log
odds L = log(p / (1 - p)) of being occupied, 0 = unknown. Per depth image:

* every valid pixel gives a ray from the camera centre to its back-projected
  point; the voxel of a return within ``max_range_m`` (depth along the optical
  axis) is a *hit*: L += ``hit_log_odds``; with ``discretize_rays`` (default)
  free space is traced once per distinct end voxel, to its centre;
* voxels the ray passes through before it (sampled at half-voxel steps, up to
  half a voxel before the return) are *misses*: L += ``miss_log_odds``; returns
  beyond ``max_range_m`` clear space up to ``max_range_m`` and mark no hit;
* each voxel changes at most once per image (hits win over misses) and L is
  clamped to ``clamp`` so a voxel can change its mind within a few images;
* with ``decay_per_s`` > 0 and stamped images, |L| shrinks by ``decay_per_s · Δt``
  toward 0 (unknown) between images, so stale geometry fades.

A voxel is occupied when L ≥ ``occupied_threshold``. Half-voxel sampling can miss a
voxel that a ray only clips at a corner (a known, conservative approximation: the
voxel keeps its earlier state). Distance queries use a ``cKDTree`` over the
occupied centres, rebuilt lazily when the map has changed since the last query.
Storage, hashing and the ``max_voxels`` bound: :mod:`dfm2.mapping.voxel_store`.
The free-space samples are walked by :mod:`dfm2.mapping.ray_traversal` (compiled
where numba is installed, ≈ 1 ms for a 240×180 frame at stride 4; NumPy otherwise).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from dfm2._checks import as_points, check_positive
from dfm2.mapping.ray_traversal import traverse
from dfm2.mapping.voxel_keys import key_centers, pack_keys
from dfm2.mapping.voxel_keys import voxel_coords as _voxel_coords
from dfm2.mapping.voxel_store import EVICTION_POLICIES, VoxelStore
from dfm2.perception.backprojection import backproject, check_pose


@dataclass(frozen=True)
class OccupancyMapConfig:
    """Settings of :class:`OccupancyMap` (log odds are natural-log, unitless).

    voxel_size_m: voxel edge [m]. max_range_m: returns beyond it only clear space [m].
    hit_log_odds (> 0) / miss_log_odds (< 0): update per observed hit / pass-through.
    clamp: (low, high) bounds of L, low < 0 < high.
    occupied_threshold: L at or above which a voxel is occupied (in (0, high]).
    decay_per_s: |L| decay rate toward 0 [1/s] between stamped images (0 = off).
    max_voxels, eviction, evict_fraction: memory bound, as in the semantic map.
    max_samples_per_chunk: ray samples processed per block (bounds temporaries).
    discretize_rays: cast one free-space ray per distinct end voxel (to its centre)
        instead of one per pixel — several times fewer samples, OctoMap's
        ``discretize`` option; the cleared set differs only at grazing angles.
    """

    voxel_size_m: float = 0.2
    max_range_m: float = 20.0
    hit_log_odds: float = 0.85
    miss_log_odds: float = -0.4
    clamp: tuple[float, float] = (-2.0, 3.5)
    occupied_threshold: float = 0.7
    decay_per_s: float = 0.0
    max_voxels: int = 5_000_000
    eviction: str = "least_recently_updated"
    evict_fraction: float = 0.05
    max_samples_per_chunk: int = 1_000_000
    discretize_rays: bool = True

    def __post_init__(self) -> None:
        check_positive(self.voxel_size_m, "voxel_size_m")
        check_positive(self.max_range_m, "max_range_m")
        check_positive(self.hit_log_odds, "hit_log_odds")
        check_positive(-self.miss_log_odds, "miss_log_odds")
        check_positive(self.decay_per_s, "decay_per_s", allow_zero=True)
        lo, hi = (float(v) for v in self.clamp)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0.0 < hi):
            raise ValueError(f"clamp: needs finite low < 0 < high, got {self.clamp!r}")
        if not 0.0 < self.occupied_threshold <= hi:
            raise ValueError(
                f"occupied_threshold: must be in (0, {hi}], got {self.occupied_threshold!r}"
            )
        for key in ("max_voxels", "max_samples_per_chunk"):
            v = getattr(self, key)
            if isinstance(v, bool) or int(v) != v or v < 1:
                raise ValueError(f"{key}: must be an integer >= 1, got {v!r}")
        if self.eviction not in EVICTION_POLICIES:
            raise ValueError(f"eviction: must be one of {sorted(EVICTION_POLICIES)}")
        if not 0.0 <= self.evict_fraction < 1.0:
            raise ValueError(f"evict_fraction: must be in [0, 1), got {self.evict_fraction!r}")


# The nearest-obstacle KD tree: on a voxel grid (many equidistant centres) leaves of
# 32 and cells not shrunk to their points (``compact_nodes=False``) answer ~1.8× faster
# than SciPy's defaults; the distances are the same.
_TREE_OPTIONS = {"leafsize": 32, "compact_nodes": False}


class OccupancyMap:
    """Sparse hashed log-odds occupancy map with lazy nearest-obstacle queries."""

    def __init__(self, config: OccupancyMapConfig | None = None) -> None:
        self.config = OccupancyMapConfig() if config is None else config
        c = self.config
        self._store = VoxelStore(c.max_voxels, c.eviction, c.evict_fraction)
        self._store.add_column("log_odds", (), np.float32, 0.0)
        self._calls = 0
        self._last_t: float | None = None
        self._tree_version = -1
        self._tree: cKDTree | None = None

    def __len__(self) -> int:
        return len(self._store)

    @property
    def nbytes(self) -> int:
        """Bytes held by the voxel arrays and index (KD tree excluded)."""
        return self._store.nbytes

    # -- integration -----------------------------------------------------------------------

    def integrate_depth(
        self,
        depth_m: ArrayLike,
        K: ArrayLike,
        T_world_cam: ArrayLike,
        pixel_stride: int = 2,
        t_s: float | None = None,
    ) -> OccupancyMap:
        """Integrate one (H, W) depth image [m] (along the optical axis; 0 / NaN / inf
        = no return) seen with intrinsics K (3, 3) from pose T_world_cam (4, 4,
        camera OpenCV RDF → world ENU); every ``pixel_stride``-th row/col is used."""
        bp = backproject(depth_m, K, T_world_cam, max_range_m=np.inf, pixel_stride=pixel_stride)
        origin = check_pose(T_world_cam)[:3, 3]
        r_max = self.config.max_range_m
        far = bp.depth_m > r_max
        ends = bp.points_world.copy()
        ends[far] = origin + (ends[far] - origin) * (r_max / bp.depth_m[far])[:, None]
        return self.integrate_rays(origin, ends, ~far, t_s=t_s, name="depth_m")

    def integrate_rays(
        self,
        origin_m: ArrayLike,
        endpoints_m: ArrayLike,
        is_hit: ArrayLike | None = None,
        t_s: float | None = None,
        name: str = "endpoints_m",
    ) -> OccupancyMap:
        """Integrate N rays from one (3,) origin to (N, 3) endpoints [m, world ENU];
        ``is_hit`` (N,) bool marks endpoints that are returns (default all)."""
        o = as_points(origin_m, "origin_m")
        if o.shape != (1, 3):
            raise ValueError(f"origin_m: expected one (3,) point, got shape {o.shape}")
        ends = as_points(endpoints_m, "endpoints_m", min_rows=0)
        hit = np.ones(len(ends), bool) if is_hit is None else np.asarray(is_hit)
        if hit.shape != (len(ends),) or hit.dtype != np.bool_:
            raise ValueError(f"is_hit: expected ({len(ends)},) bool, got {hit.shape} {hit.dtype}")
        t = self._check_time(t_s)
        vs = self.config.voxel_size_m
        _voxel_coords(np.vstack([o, ends]), vs, name)  # range check for the whole segment set
        hit_keys = np.unique(pack_keys(_voxel_coords(ends[hit], vs, name)))
        if self.config.discretize_rays:  # one ray per distinct end voxel (OctoMap-style)
            far_keys = np.unique(pack_keys(_voxel_coords(ends[~hit], vs, name)))
            ends = key_centers(np.concatenate([hit_keys, far_keys]), vs)
            hit = np.arange(len(ends)) < hit_keys.size
        free = self._free_keys(o[0], ends, hit)
        free = free[~np.isin(free, hit_keys, assume_unique=True)]
        keys = np.concatenate([free, hit_keys])
        if keys.size > self.config.max_voxels:
            raise ValueError(f"{name}: one image spans {keys.size} voxels > max_voxels")
        self._decay(t)
        self._calls += 1
        order = np.argsort(keys)
        stamp = float(self._calls if t is None else t)
        rows, _ = self._store.upsert(keys[order], stamp, np.ones(keys.size, np.int64), name)
        c = self.config
        delta = np.where(order >= free.size, c.hit_log_odds, c.miss_log_odds)
        L = self._store.column("log_odds")
        L[rows] = np.clip(L[rows] + delta, c.clamp[0], c.clamp[1])
        return self

    def _check_time(self, t_s: float | None) -> float | None:
        if t_s is None:
            return None
        t = float(t_s)
        if not np.isfinite(t) or (self._last_t is not None and t < self._last_t):
            raise ValueError(
                f"t_s: must be finite and >= the last stamp {self._last_t}, got {t_s!r}"
            )
        return t

    def _decay(self, t: float | None) -> None:
        if t is not None and self._last_t is not None and self.config.decay_per_s > 0:
            rows = self._store.active_rows()
            L = self._store.column("log_odds")
            step = self.config.decay_per_s * (t - self._last_t)
            L[rows] = np.sign(L[rows]) * np.maximum(np.abs(L[rows]) - step, 0.0)
            self._store.version += 1
        if t is not None:
            self._last_t = t

    def _free_keys(
        self, origin: NDArray[np.float64], ends: NDArray[np.float64], hit: NDArray[np.bool_]
    ) -> NDArray[np.int64]:
        """Sorted unique keys of the voxels the rays pass through (before any hit)."""
        vs = self.config.voxel_size_m
        step = 0.5 * vs
        vec = ends - origin
        length = np.sqrt(np.einsum("ij,ij->i", vec, vec))
        dirs = vec / np.maximum(length, 1e-12)[:, None]
        reach = np.where(hit, length - step, length)  # stop half a voxel before a return
        n = np.where(reach >= 0, np.floor(np.maximum(reach, 0.0) / step).astype(np.int64) + 1, 0)
        total = int(n.sum())
        if total == 0:
            return np.zeros(0, np.int64)
        ends_cum = np.cumsum(n)
        chunk = self.config.max_samples_per_chunk
        cuts = np.searchsorted(ends_cum, np.arange(chunk, total, chunk), side="right")
        bounds = np.unique(np.r_[0, cuts, n.size])
        parts = [  # blocks of rays, not rays
            traverse(origin, dirs[a:b], n[a:b], step, vs) for a, b in itertools.pairwise(bounds)
        ]
        return parts[0] if len(parts) == 1 else np.unique(np.concatenate(parts))

    # -- queries ---------------------------------------------------------------------------

    def log_odds_at(self, points: ArrayLike) -> NDArray[np.float32]:
        """(N,) log odds of the voxels holding (N, 3) points [m]; 0 where unknown."""
        P = as_points(points, "points", min_rows=0)
        rows = self._store.index.lookup(
            pack_keys(_voxel_coords(P, self.config.voxel_size_m, "points"))
        )
        L = self._store.column("log_odds")
        return np.where(rows >= 0, L[np.maximum(rows, 0)], 0.0).astype(np.float32)

    def occupied_centers(self) -> NDArray[np.float64]:
        """(M, 3) centres [m] of voxels with log odds ≥ ``occupied_threshold``."""
        rows = self._store.active_rows()
        rows = rows[self._store.column("log_odds")[rows] >= self.config.occupied_threshold]
        return key_centers(self._store.column("keys")[rows], self.config.voxel_size_m)

    def _kdtree(self) -> cKDTree | None:
        if self._tree_version != self._store.version:
            centers = self.occupied_centers()
            self._tree = cKDTree(centers, **_TREE_OPTIONS) if len(centers) else None
            self._tree_version = self._store.version
        return self._tree

    def distance_to_nearest(
        self, points: ArrayLike, max_distance_m: float = np.inf
    ) -> NDArray[np.float64]:
        """(N,) Euclidean distance [m] from (N, 3) points to the nearest occupied voxel
        centre; ``inf`` when nothing is occupied or nothing lies within
        ``max_distance_m`` (a bound makes the KD-tree search cheaper)."""
        P = as_points(points, "points", min_rows=0)
        bound = float(max_distance_m)
        if not bound >= 0:
            raise ValueError(f"max_distance_m: must be >= 0, got {max_distance_m!r}")
        tree = self._kdtree()
        if tree is None:
            return np.full(P.shape[0], np.inf)
        return tree.query(P, k=1, distance_upper_bound=bound)[0]

    def distance_to_nearest_below(self, points: ArrayLike, bound_m: float) -> NDArray[np.float64]:
        """(N,) the distance [m] from (N, 3) points to the nearest occupied voxel
        centre where it is below ``bound_m`` [m] (> 0), ``inf`` elsewhere: a bounded
        search, much cheaper on a voxel grid (the planner's clearance asks this)."""
        b = check_positive(bound_m, "bound_m")
        return self.distance_to_nearest(points, max_distance_m=b)

    def is_free(self, points: ArrayLike, radius_m: float) -> NDArray[np.bool_]:
        """(N,) True where no occupied voxel centre lies within ``radius_m`` [m] of the
        point (unknown space counts as free)."""
        r = check_positive(radius_m, "radius_m", allow_zero=True)
        return self.distance_to_nearest(points, max_distance_m=np.nextafter(r, np.inf)) > r
