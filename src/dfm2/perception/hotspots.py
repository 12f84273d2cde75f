"""Hotspot search (paper §IV-A): dense features vs the danger library, by thresholding.

For each of K library embeddings, the cosine similarity to every feature cell is
computed in one matmul ((h·w, D) × (D, K)), thresholded, and the (h, w) masks are
upsampled to image (or any output) resolution by nearest neighbour: each output
pixel takes the cell that contains its centre. Cells tile the image from the top-left
at ``features.stride_px`` pixels when the grid matches that tiling
(``h == ceil(H / stride_px)``, partial last cells allowed, as the simulator's label
encoder produces); otherwise (e.g. an encoder that resizes the image) the cells are
taken to span the image evenly.

Default threshold 0.6: in the all-MiniLM-L6-v2 space (``sim-labels`` encoder) an
entry of "industrial floor fan" scores 0.67 against "desk fan", 0.63 against
"pedestal fan", but 0.57 against "floor air vent", 0.35 against "concrete floor",
0.18 against "metal shelving rack" and 0.10 against "cardboard box"; "box fan" vs
"cardboard box" is 0.57. A threshold of 0.6 re-identifies fans of another kind while
rejecting those look-alike labels (docs/perception.md lists the measurements). It is
a property of the feature space: SigLIP / NaRadio similarities live on another scale
and need their own calibrated threshold (pass ``thresholds=``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2.perception.base import DenseFeatures

UPSAMPLE_MODES = ("nearest",)


@dataclass(frozen=True)
class HotspotConfig:
    """Parameters of :func:`hotspot_search`.

    threshold: cosine similarity at or above which a cell matches an entry, in
        [-1, 1]; used when ``hotspot_search`` gets no ``thresholds``.
    upsample: how masks reach output resolution; only "nearest" is implemented.
    """

    threshold: float = 0.6
    upsample: str = "nearest"

    def __post_init__(self) -> None:
        t = float(self.threshold)
        if not (np.isfinite(t) and -1.0 <= t <= 1.0):
            raise ValueError(f"threshold: must be finite in [-1, 1], got {self.threshold!r}")
        if self.upsample not in UPSAMPLE_MODES:
            raise ValueError(f"upsample: must be one of {UPSAMPLE_MODES}, got {self.upsample!r}")


@dataclass(frozen=True)
class HotspotResult:
    """Result of :func:`hotspot_search` for K library entries.

    similarity: (K, h, w) float32 cosine similarity of each entry to each feature cell.
    masks: (K, H, W) bool, similarity ≥ the entry's threshold, at output resolution.
    best_entry: (H, W) int32 index of the most similar entry among those whose mask is
        on at the pixel (ties → lowest index), -1 where no mask is on.
    best_similarity: (H, W) float32 similarity of ``best_entry`` where it is ≥ 0, else
        the highest similarity of any entry (so with one global threshold it is the
        per-pixel maximum everywhere); -1 everywhere when K = 0.
    thresholds: (K,) float32 thresholds used.
    """

    similarity: NDArray[np.float32]
    masks: NDArray[np.bool_]
    best_entry: NDArray[np.int32]
    best_similarity: NDArray[np.float32]
    thresholds: NDArray[np.float32]

    @property
    def any_mask(self) -> NDArray[np.bool_]:
        """(H, W) bool: some entry matches the pixel."""
        return self.best_entry >= 0


def _cell_index(n_out: int, n_img: int, n_cells: int, stride: int) -> NDArray[np.intp]:
    """(n_out,) feature-cell index of each output pixel along one axis."""
    centres = (np.arange(n_out) + 0.5) * (n_img / n_out)  # image-pixel coordinates
    if stride >= 1 and n_cells == math.ceil(n_img / stride):
        idx = np.floor(centres / stride)
    else:
        idx = np.floor(centres * (n_cells / n_img))
    return np.clip(idx.astype(np.intp), 0, n_cells - 1)


def _library(library_embeddings: ArrayLike, D: int) -> NDArray[np.float64]:
    try:
        lib = np.asarray(library_embeddings, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"library_embeddings: cannot be read as a float array ({exc})") from None
    if lib.size == 0:
        if lib.ndim == 2 and lib.shape[1] not in (0, D):
            raise ValueError(f"library_embeddings: expected (K, {D}), got shape {lib.shape}")
        return np.zeros((0, D))
    if lib.ndim != 2 or lib.shape[1] != D:
        raise ValueError(
            f"library_embeddings: expected (K, {D}) to match the features' D={D}, "
            f"got shape {lib.shape}"
        )
    if not np.all(np.isfinite(lib)):
        raise ValueError("library_embeddings: contains non-finite values")
    norms = np.linalg.norm(lib, axis=1, keepdims=True)
    if np.any(norms == 0):
        raise ValueError(f"library_embeddings: row(s) {np.flatnonzero(norms == 0)} are zero")
    return lib / norms


def _thresholds(thresholds: float | ArrayLike | None, K: int, default: float) -> NDArray:
    if thresholds is None:
        return np.full(K, default)
    thr = np.asarray(thresholds, dtype=np.float64)
    if thr.ndim == 0:
        thr = np.full(K, float(thr))
    if thr.shape != (K,):
        raise ValueError(f"thresholds: expected a float or shape ({K},), got shape {thr.shape}")
    if not np.all(np.isfinite(thr)):
        raise ValueError("thresholds: must be finite")
    return thr


def hotspot_search(
    features: DenseFeatures,
    library_embeddings: ArrayLike,
    thresholds: float | ArrayLike | None = None,
    output_shape: tuple[int, int] | None = None,
    config: HotspotConfig = HotspotConfig(),
) -> HotspotResult:
    """Masks of where each library entry appears in ``features`` (see module docstring).

    Parameters
    ----------
    features: (h, w, D) dense features of one image.
    library_embeddings: (K, D) entry embeddings (rows are normalised here; K may be 0).
    thresholds: one float for all entries or (K,) per entry; None → config.threshold.
    output_shape: (H, W) of the masks; None → ``features.image_shape``.
    config: default threshold and upsampling mode.
    """
    if not isinstance(features, DenseFeatures):
        raise ValueError(f"features: expected DenseFeatures, got {type(features).__name__}")
    F = np.asarray(features.features, dtype=np.float32)
    if F.ndim != 3 or F.shape[0] == 0 or F.shape[1] == 0:
        raise ValueError(f"features: expected (h, w, D) features, got shape {F.shape}")
    h, w, D = F.shape
    lib = _library(library_embeddings, D)
    K = lib.shape[0]
    thr = _thresholds(thresholds, K, float(config.threshold))
    if output_shape is None:
        output_shape = tuple(features.image_shape)
    if len(output_shape) != 2 or any(
        isinstance(n, bool) or int(n) != n or n < 1 for n in output_shape
    ):
        raise ValueError(f"output_shape: expected (H, W) positive ints, got {output_shape!r}")
    Ho, Wo = int(output_shape[0]), int(output_shape[1])
    H_img, W_img = (int(n) for n in features.image_shape)

    # DenseFeatures are L2-normalised by contract: one float32 matmul gives cosines.
    cells = F.reshape(h * w, D)
    sim = (cells @ lib.T.astype(np.float32)).T.reshape(K, h, w)  # (K, h, w)
    grid = sim >= thr[:, None, None]

    if K:
        masked = np.where(grid, sim, -np.inf)
        best = np.argmax(masked, axis=0)
        on = grid.any(axis=0)
        best_entry_grid = np.where(on, best, -1)
        best_sim_grid = np.where(on, np.take_along_axis(sim, best[None], 0)[0], sim.max(axis=0))
    else:
        best_entry_grid = np.full((h, w), -1)
        best_sim_grid = np.full((h, w), -1.0)

    ri = _cell_index(Ho, H_img, h, int(features.stride_px))[:, None]
    ci = _cell_index(Wo, W_img, w, int(features.stride_px))[None, :]
    return HotspotResult(
        similarity=sim.astype(np.float32),
        masks=grid[:, ri, ci],
        best_entry=best_entry_grid[ri, ci].astype(np.int32),
        best_similarity=best_sim_grid[ri, ci].astype(np.float32),
        thresholds=thr.astype(np.float32),
    )
