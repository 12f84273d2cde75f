"""What a rerun recording draws, as plain arrays and text (:mod:`dfm2.eval.common.rerun_log`
logs them): a learned field sampled on a grid, colours for values, the lines that
annotate an event, the viewer layout. Nothing here writes a file or touches an agent.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

FIELD_MAX_POINTS = 40_000  # grid points a field is sampled on, at most
FIELD_KEEP_FRACTION = 0.1  # keep grid points whose |μ − b| is at least this share of the peak


def value_colors(values: ArrayLike, lo: float, hi: float, cmap: str = "viridis") -> NDArray:
    """(N, 3) uint8 RGB colours of ``values`` (N,) on matplotlib's ``cmap``, ``lo`` at
    its bottom and ``hi`` at its top (clipped; NaN and −inf take the bottom)."""
    import matplotlib

    v = np.asarray(values, dtype=float).reshape(-1)
    span = hi - lo if hi > lo else 1.0
    x = np.clip(np.nan_to_num((v - lo) / span, nan=0.0, neginf=0.0, posinf=1.0), 0.0, 1.0)
    rgba = matplotlib.colormaps[cmap](x)
    return np.round(255.0 * rgba[:, :3]).astype(np.uint8)


def best_scores(scores: ArrayLike) -> FloatArray:
    """(n,) each voxel's highest library similarity of a (n, K) score table (NaN = not
    scored); −inf for a voxel scored for no entry (or K = 0)."""
    s = np.asarray(scores, dtype=float)
    if s.ndim != 2 or s.shape[1] == 0:
        return np.full(s.shape[0] if s.ndim else 0, -np.inf)
    return np.where(np.isnan(s), -np.inf, s).max(axis=1)


def field_cloud(field: Any, max_points: int = FIELD_MAX_POINTS) -> tuple[FloatArray, FloatArray]:
    """A fitted :class:`~dfm2.disturbance.VoxelKernelField` as a point cloud: (points
    (N, 3) [m, world], μ (N,) [m]) on a regular grid over its support box (outside it
    the field is its floor b), spacing min(ℓxy, ℓz) / 2 (coarser if the grid would
    pass ``max_points``), keeping the points where |μ − b| ≥ 10 % of its peak."""
    lo, hi = np.asarray(field.support_box_m, dtype=float)
    ls_xy, ls_z = field.length_scales_m
    step = max(min(ls_xy, ls_z) / 2.0, 0.05)
    extent = np.maximum(hi - lo, step)
    n_cells = float(np.prod(np.ceil(extent / step) + 1))
    if n_cells > max_points:
        step *= (n_cells / max_points) ** (1.0 / 3.0)
    axes = [np.arange(lo[k], hi[k] + 0.5 * step, step) for k in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    mu = np.asarray(field.predict(grid), dtype=float)
    rise = np.abs(mu - float(field.offset_))
    peak = float(rise.max()) if rise.size else 0.0
    if peak <= 0.0:
        return np.zeros((0, 3)), np.zeros(0)
    keep = rise >= FIELD_KEEP_FRACTION * peak
    return grid[keep], mu[keep]


def _fit_text(fit: dict[str, Any]) -> str:
    return (
        f"field ℓxy {fit['length_scale_xy_m']:.2f} m, ℓz {fit['length_scale_z_m']:.2f} m, "
        f"A {fit['A']:.4f}, b {fit['b']:.4f}"
    )


def event_lines(index: int, event: dict[str, Any]) -> tuple[str, str]:
    """(onset line, offset line) of an event record of an agent summary: when ν
    crossed θ and how high it went; then its cause and fitted field, or why the slow
    loop stopped."""
    cause = event.get("cause")
    onset = (
        f"event {index}: ν > θ from {event['onset_s']:.2f} s, peak ν {event['peak_nu']:.3f} m"
        + (f", cause {cause!r}" if cause else "")
    )
    end = f"event {index} ends at {event['offset_s']:.2f} s"
    fit = event.get("fit")
    if cause:
        end += f": {cause!r}" + (f"; {_fit_text(fit)}" if fit and "A" in fit else "")
    for key in ("skipped", "failure"):
        if key in event:
            end += f"; {key}: {event[key]}"
    return onset, end


def blueprint(rr: Any) -> Any:
    """The viewer's default layout: the 3D world on the left; the camera's colour and
    depth, ν(t) with θ, and the event log on the right."""
    rrb = rr.blueprint
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="world (ENU, m)"),
            rrb.Vertical(
                rrb.Horizontal(
                    rrb.Spatial2DView(origin="/world/camera/rgb", name="colour"),
                    rrb.Spatial2DView(origin="/world/camera/depth", name="depth"),
                ),
                rrb.TimeSeriesView(origin="/signal", name="ν(t) and θ [m]"),
                rrb.TextLogView(origin="/events", name="events"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
