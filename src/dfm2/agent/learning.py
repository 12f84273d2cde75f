"""Characterising a localised cause (§IV-D): which field to fit, with which shape.

:func:`fit_cause_field` picks, in this order:

1. ``"refine"`` — the cause matches a library entry (cosine ≥ ``merge_similarity``)
   that already has a field: that entry's shape and intensity posterior are
   transferred to the new cause voxels and the event's samples are added with
   ``partial_fit`` (experience accumulates instead of being replaced);
2. ``"class-prior"`` — the :class:`~dfm2.disturbance.ShapePriorTable` has a shape
   for the cause's class: shape fixed, intensity fitted (the BLR of §IV-D-2);
3. ``"fixed-default"`` — fewer than ``min_free_fit_samples`` samples, or the event's
   ν is constant: shape fixed to ``default_length_scales_m``;
4. ``"free"`` — shape and intensity fitted (VarPro, :meth:`VoxelKernelField.fit`);
   ``"free-xy"`` when the samples span less than ``min_z_spread_m`` in height or
   the free fit ends on a bound of ``length_scale_bounds_m`` (not identified) (a
   robot flying at one altitude cannot tell how tall the disturbance is): ℓz is
   held at the default and ℓxy is chosen on a log grid (each point an exact linear
   solve for [A, b]; shapes whose floor b comes out negative — every sample inside
   the field, nothing to anchor the floor — are skipped) from ``min_reach_ratio`` ×
   the distance between the cause
   voxels and the nearest sample at ≥ half the strongest target, up to the
   configured maximum. One straight pass
   only measures the profile *along* the path; an isotropic ℓxy fitted to it alone
   came out at 0.37 m for a fan felt 1.1 m away, a field that has all but vanished
   0.3 m further across the aisle. The bound makes the field reach where the
   disturbance was actually felt. The shape is then pooled into the
   class prior. A shape fit that fails, ends at the upper ℓxy bound or explains
   less than ``min_fit_r2`` of the variance falls back to 3 (and is not pooled).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import is_constant
from dfm2.agent.config import AgentConfig
from dfm2.disturbance import ShapePriorTable, VoxelKernelField
from dfm2.library import DangerLibrary

FloatArray = NDArray[np.float64]


def fit_cause_field(
    description: str,
    embedding: NDArray[np.float32],
    centers_m: FloatArray,
    X_m: FloatArray,
    nu: FloatArray,
    library: DangerLibrary,
    priors: ShapePriorTable,
    config: AgentConfig,
    signal_kind: str = "tracking_error",
) -> tuple[VoxelKernelField, dict[str, Any]]:
    """A fitted field on cause voxels (V, 3) [m] from samples X (N, 3) [m], ν (N,).

    Returns the field and facts about the fit (``mode``, ``n_samples``, ``r2``, and
    ``refined_entry_id`` for mode "refine")."""
    info: dict[str, Any] = {"n_samples": len(nu)}
    hits = library.match(embedding, k=1, signal_kind=signal_kind)[0]
    if (
        hits
        and hits[0].similarity >= config.fit.merge_similarity
        and hits[0].entry.field is not None
    ):
        old = hits[0].entry
        field = VoxelKernelField.from_params(old.field, centers_m).partial_fit(X_m, nu)
        info.update(mode="refine", refined_entry_id=old.entry_id)
    else:
        field, mode = _fit_new(description, centers_m, X_m, nu, priors, config)
        info["mode"] = mode
    info["r2"] = float(field.score(X_m, nu)) if not is_constant(nu) else 0.0
    return field, info


def _fit_new(
    description: str,
    centers_m: FloatArray,
    X_m: FloatArray,
    nu: FloatArray,
    priors: ShapePriorTable,
    config: AgentConfig,
) -> tuple[VoxelKernelField, str]:
    prior = priors.get(description)
    if prior is not None:
        f = VoxelKernelField(config.fit.field, fixed_length_scales_m=prior.length_scales_m)
        return f.fit(centers_m, X_m, nu), "class-prior"
    if len(nu) >= config.fit.min_free_fit_samples and not is_constant(nu):
        lo, hi = config.fit.field.length_scale_bounds_m
        try:
            f, mode = None, "free-xy"
            if np.ptp(X_m[:, 2]) >= config.fit.min_z_spread_m:
                f, mode = VoxelKernelField(config.fit.field).fit(centers_m, X_m, nu), "free"
                if any(v <= lo * 1.01 or v >= hi * 0.99 for v in f.length_scales_m):
                    f, mode = None, "free-xy"  # a shape at its bounds is not identified
                elif f.offset_ < 0:
                    f, mode = None, "free-xy"  # no sample outside its influence
            if f is None:
                f = _fit_xy(centers_m, X_m, nu, config)
        except ValueError:
            f = None
        if (
            f is not None
            and f.length_scale_xy_ < hi * 0.99
            and f.score(X_m, nu) >= config.fit.min_fit_r2
        ):
            priors.observe(description, f)
            return f, mode
    f = VoxelKernelField(
        config.fit.field, fixed_length_scales_m=tuple(config.fit.default_length_scales_m)
    )
    return f.fit(centers_m, X_m, nu), "fixed-default"


def _fit_xy(
    centers_m: FloatArray, X_m: FloatArray, nu: FloatArray, config: AgentConfig
) -> VoxelKernelField:
    """Best ℓxy on a log grid with ℓz fixed to the default (see module docstring)."""
    lo, hi = config.fit.field.length_scale_bounds_m
    lz = float(config.fit.default_length_scales_m[1])
    strong = X_m[nu >= 0.5 * float(np.max(nu))]  # where the disturbance was strong
    reach = float(np.min(np.linalg.norm(strong[:, None] - centers_m[None], axis=2)))
    lo = min(max(lo, config.fit.min_reach_ratio * reach), hi)
    best, best_rss, first = None, np.inf, None
    for lxy in np.geomspace(lo, hi, 24):  # 24 exact linear solves, not a loop over data
        f = VoxelKernelField(config.fit.field, fixed_length_scales_m=(float(lxy), lz))
        f.fit(centers_m, X_m, nu)
        first = first or f
        if f.offset_ < 0:  # a floor below zero: the field has no outside — not localised
            continue
        rss = float(np.sum((nu - f.predict(X_m)) ** 2))
        if rss < best_rss:
            best, best_rss = f, rss
    assert first is not None
    return best if best is not None else first


def field_summary(field: Any) -> dict[str, float | int] | None:
    """ℓxy, ℓz, A, b, std(A), σ_n, N of a fitted field or of its ``FieldParams``."""
    if field is None:
        return None
    if isinstance(field, VoxelKernelField):
        field = field.to_params()
    return {
        "length_scale_xy_m": float(field.length_scale_xy_m),
        "length_scale_z_m": float(field.length_scale_z_m),
        "A": float(field.weight_mean[0]),
        "b": float(field.weight_mean[1]),
        "std_A": float(np.sqrt(max(field.weight_cov[0][0], 0.0))),
        "noise_std": float(np.sqrt(field.noise_var)),
        "n_samples": int(field.n_samples),
    }
