"""Voxel keys: packing voxel indices into int64, grouping points, and the key → row index.

Voxel coordinates: voxel (i, j, k) holds the world points (ENU) [m] with
``floor(p / voxel_size_m) == (i, j, k)``; its centre is ``(ijk + 0.5) · voxel_size_m``.

Hashing: each (i, j, k) with |i|, |j|, |k| < 2²⁰ is packed into one int64 key
(21 bits per axis, offset by 2²⁰, i in the high bits), so sorting keys sorts voxels
lexicographically and a batch of N points is grouped by voxel with one argsort.
At 0.2 m voxels the packable world is ±209 km per axis.

Index: key → row lives in two sorted arrays, a large *main* and a small *delta*;
lookups are ``np.searchsorted`` in both, new keys go into the delta (O(|delta|)
insert) and the delta is merged into the main when it exceeds 1/16 of it (O(n),
amortised O(1) per insert). No Python loop runs over points or voxels.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

KEY_BITS = 21
KEY_OFFSET = 1 << (KEY_BITS - 1)
_KEY_MASK = (1 << KEY_BITS) - 1


def voxel_coords(
    points: ArrayLike, voxel_size_m: float, name: str = "points_world"
) -> NDArray[np.int64]:
    """(N, 3) int64 voxel indices of (N, 3) world points [m]; ``ValueError`` naming
    ``name`` for a bad shape, non-finite points or points beyond the packable range."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name}: expected (N, 3) points, got shape {p.shape}")
    ijk = np.floor(p * (1.0 / voxel_size_m))
    # NaN fails both comparisons, inf the range: one check covers non-finite input
    if ijk.size and not (ijk.min() >= -KEY_OFFSET and ijk.max() < KEY_OFFSET):
        lim = KEY_OFFSET * voxel_size_m
        raise ValueError(f"{name}: points must be finite and within ±{lim:.0f} m of the origin")
    return ijk.astype(np.int64)


def pack_keys(ijk: NDArray[np.int64]) -> NDArray[np.int64]:
    """(N,) int64 keys of (N, 3) voxel indices (each in [-2²⁰, 2²⁰))."""
    u = ijk.astype(np.int64) + KEY_OFFSET
    return (u[:, 0] << (2 * KEY_BITS)) | (u[:, 1] << KEY_BITS) | u[:, 2]


def unpack_keys(keys: NDArray[np.int64]) -> NDArray[np.int64]:
    """(N, 3) voxel indices of (N,) keys (inverse of :func:`pack_keys`)."""
    k = np.asarray(keys, dtype=np.int64)
    out = np.stack([k >> (2 * KEY_BITS), (k >> KEY_BITS) & _KEY_MASK, k & _KEY_MASK], axis=1)
    return out - KEY_OFFSET


def key_centers(keys: NDArray[np.int64], voxel_size_m: float) -> NDArray[np.float64]:
    """(N, 3) voxel centres [m] of (N,) keys."""
    return (unpack_keys(keys) + 0.5) * voxel_size_m


@dataclass(frozen=True)
class KeyGroups:
    """Points grouped by voxel key.

    order: (N,) permutation sorting the points by key.
    starts: (G,) first position in ``order`` of each group.
    keys: (G,) sorted unique keys.
    counts: (G,) points per group.
    """

    order: NDArray[np.intp]
    starts: NDArray[np.intp]
    keys: NDArray[np.int64]
    counts: NDArray[np.int64]

    @property
    def group_of_sorted(self) -> NDArray[np.int64]:
        """(N,) group index of each point in sorted order."""
        return np.repeat(np.arange(len(self.keys), dtype=np.int64), self.counts)


def group_keys(keys: NDArray[np.int64]) -> KeyGroups:
    """Group (N,) keys with one argsort (N = 0 gives empty groups). The order inside a
    group is deterministic but unspecified (quicksort is ~4x faster than stable)."""
    order = np.argsort(keys)
    sk = keys[order]
    if sk.size == 0:
        e = np.zeros(0, np.intp)
        return KeyGroups(order, e, sk, np.zeros(0, np.int64))
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    counts = np.diff(np.r_[starts, sk.size]).astype(np.int64)
    return KeyGroups(order, starts, sk[starts], counts)


def _find(sorted_keys: NDArray[np.int64], keys: NDArray[np.int64]) -> tuple[np.ndarray, np.ndarray]:
    """Positions of ``keys`` in ``sorted_keys`` and whether each is present."""
    if sorted_keys.size == 0:
        return np.zeros(keys.size, np.intp), np.zeros(keys.size, bool)
    pos = np.minimum(np.searchsorted(sorted_keys, keys), sorted_keys.size - 1)
    return pos, sorted_keys[pos] == keys


@dataclass
class KeyIndex:
    """key → row as a sorted main array plus a small sorted delta (see module doc)."""

    main_keys: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    main_rows: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    delta_keys: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    delta_rows: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.main_keys.size + self.delta_keys.size)

    @property
    def nbytes(self) -> int:
        arrays = (self.main_keys, self.main_rows, self.delta_keys, self.delta_rows)
        return int(sum(a.nbytes for a in arrays))

    def lookup(self, keys: NDArray[np.int64]) -> NDArray[np.int64]:
        """(N,) row of each key, -1 where absent."""
        rows = np.full(keys.size, -1, np.int64)
        for ks, rs in ((self.main_keys, self.main_rows), (self.delta_keys, self.delta_rows)):
            pos, hit = _find(ks, keys)
            rows[hit] = rs[pos[hit]]
        return rows

    def insert(self, keys: NDArray[np.int64], rows: NDArray[np.int64]) -> None:
        """Add sorted, unique keys that are not yet present."""
        pos = np.searchsorted(self.delta_keys, keys)
        self.delta_keys = np.insert(self.delta_keys, pos, keys)
        self.delta_rows = np.insert(self.delta_rows, pos, rows)
        if self.delta_keys.size > max(4096, self.main_keys.size // 16):
            self.merge()

    def merge(self) -> None:
        """Fold the delta into the main array (O(n): timsort merges two sorted runs)."""
        keys = np.concatenate([self.main_keys, self.delta_keys])
        order = np.argsort(keys, kind="stable")
        self.main_keys = keys[order]
        self.main_rows = np.concatenate([self.main_rows, self.delta_rows])[order]
        self.delta_keys = np.zeros(0, np.int64)
        self.delta_rows = np.zeros(0, np.int64)

    def remove(self, keys: NDArray[np.int64]) -> None:
        """Drop ``keys`` (absent keys are ignored)."""
        for part in ("main", "delta"):
            ks, rs = getattr(self, f"{part}_keys"), getattr(self, f"{part}_rows")
            pos, hit = _find(ks, keys)
            keep = np.ones(ks.size, bool)
            keep[pos[hit]] = False
            setattr(self, f"{part}_keys", ks[keep])
            setattr(self, f"{part}_rows", rs[keep])
