"""Settings and result types of the semantic voxel map (:mod:`dfm2.mapping.semantic_voxels`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import check_positive
from dfm2.mapping.voxel_store import EVICTION_POLICIES

FEATURE_DTYPES = ("float16", "float32")
SCORE_REDUCTIONS = ("max", "mean")


@dataclass(frozen=True)
class SemanticVoxelMapConfig:
    """Settings of :class:`~dfm2.mapping.SemanticVoxelMap`.

    voxel_size_m: voxel edge [m].
    max_voxels: hard bound on the number of voxels held.
    eviction: which voxels go when the bound is hit — ``"least_recently_updated"``
        (oldest ``stamp`` first) or ``"fewest_hits"``; voxels touched by the
        current batch are never evicted, ties go to the lowest row.
    evict_fraction: on overflow evict down to ``(1 - evict_fraction) · max_voxels``
        so the O(n) eviction runs once per ``evict_fraction · max_voxels`` new voxels.
    feature_dtype: ``"float16"`` (default, half the memory) or ``"float32"``.
    score_reduction: ``"max"`` (highest similarity ever seen) or ``"mean"``
        (weighted running mean, needs 4K more bytes per voxel).
    """

    voxel_size_m: float = 0.2
    max_voxels: int = 2_000_000
    eviction: str = "least_recently_updated"
    evict_fraction: float = 0.05
    feature_dtype: str = "float16"
    score_reduction: str = "max"

    def __post_init__(self) -> None:
        check_positive(self.voxel_size_m, "voxel_size_m")
        mv = self.max_voxels
        if isinstance(mv, bool) or not isinstance(mv, int | np.integer) or mv < 1:
            raise ValueError(f"max_voxels: must be an integer >= 1, got {mv!r}")
        choices = {
            "eviction": tuple(EVICTION_POLICIES),
            "feature_dtype": FEATURE_DTYPES,
            "score_reduction": SCORE_REDUCTIONS,
        }
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ValueError(f"{key}: must be one of {allowed}, got {getattr(self, key)!r}")
        if not 0.0 <= self.evict_fraction < 1.0:
            raise ValueError(f"evict_fraction: must be in [0, 1), got {self.evict_fraction!r}")


class VoxelMatches(NamedTuple):
    """Voxels passing a query: (M, 3) centres [m] and (M,) scores, in row order."""

    centers_m: NDArray[np.float64]
    scores: NDArray[np.float32]


class SemanticVoxels(NamedTuple):
    """Copy of every voxel of a map, one row per voxel (row order).

    centers_m: (n, 3) voxel centres, world ENU [m].
    features: (n, D) running-mean features (stored dtype, not re-normalised).
    weights: (n,) float32 summed point weights.
    hits: (n,) int64 points integrated.
    stamps: (n,) float64 stamp of the last update.
    scores: (n, K) float32 per-entry scores, NaN = not scored.
    """

    centers_m: NDArray[np.float64]
    features: NDArray[np.floating]
    weights: NDArray[np.float32]
    hits: NDArray[np.int64]
    stamps: NDArray[np.float64]
    scores: NDArray[np.float32]
