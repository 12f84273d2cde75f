"""Hazard cost terms: what the methods of DESIGN.md's "Methods compared" table add to
the shared trajectory-library cost.

| method                        | term                                   |
|-------------------------------|----------------------------------------|
| ``droan-gl``                  | none (``hazard=None``)                 |
| ``pro-active``                | :class:`GaussianHazardCost`            |
| ``pro-active-avoid``          | :class:`SphereKeepOutCost`             |
| ``dfm2-avoid-1.5`` / ``-2.5`` | :class:`SphereKeepOutCost`, fixed radii |
| ``dfm2``                      | :class:`FieldHazardCost`               |

Every term maps rollout points (P, T, 3) [m, world ENU] to a non-negative (P, T)
cost per sample (any leading shape works: (N, 3) → (N,)), evaluated for all
samples in one batch. ``inf`` marks a forbidden sample. The planner averages the
per-sample cost over a primitive's samples and multiplies by ``w_hazard``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import as_float_array, as_points, check_positive
from dfm2.disturbance.kernel import points_in_box
from dfm2.disturbance.kernel_field import VoxelKernelField
from dfm2.planning.base import KEEP_OUT_COST, HazardCost

FloatArray = NDArray[np.float64]

__all__ = [
    "FieldHazardCost",
    "GaussianHazardCost",
    "RelaxedCost",
    "SphereKeepOutCost",
    "SumCost",
]


def _flat(points: ArrayLike) -> tuple[FloatArray, tuple[int, ...]]:
    X = as_float_array(points, "points", last_dim=3)
    return X.reshape(-1, 3), X.shape[:-1]


def _per_item(value: ArrayLike, name: str, m: int, *, allow_zero: bool = False) -> FloatArray:
    """A scalar or (M,) array of finite values > 0 (or ≥ 0) broadcast to (M,)."""
    a = as_float_array(value, name)
    if a.ndim > 1 or (a.ndim == 1 and len(a) != m):
        raise ValueError(f"{name}: expected a scalar or ({m},) array, got shape {a.shape}")
    if np.any(a < 0) or (not allow_zero and np.any(a == 0)):
        raise ValueError(f"{name}: must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return np.broadcast_to(a, (m,)).astype(float)


class FieldHazardCost:
    """Σ_fields (μ_f(x) − b_f + κ(σ_f(x) − σ0_f))⁺: the dfm2 term, w·(μ + κσ) above
    each learned field's floor.

    fields: fitted disturbance fields (any number, also none); kappa: κ ≥ 0, the
    weight of the predictive std; baseline: remove each field's floor; displaces:
    the fields model a displacement of the robot [m] (tracking error), so the cost
    at x is also how far the robot may be pushed there — the trajectory-library
    planner then keeps room for that push next to obstacles (its squeeze term).

    The floor is what a field predicts far from all its voxels (φ_ker = 0): the mean
    b = ``offset_`` (the signal's noise floor) and the std σ0 = √(σ_n² + Σ_w[b, b]).
    With ``baseline=True`` (default) both are subtracted, so the cost is exactly 0
    away from every hazard and grows only where a field predicts disturbance *above*
    its floor, or is uncertain about it. A floor is the same for every sample, so it
    would not change which primitive wins, but ten fields would add ten floors to
    every sample and make the hazard term's size meaningless next to the geometric
    terms. ``baseline=False`` gives the paper's literal (μ + κσ)⁺.

    The floors are read at every call, so fields updated by ``partial_fit`` stay
    consistent. Values are in the monitored signal's unit per sample. Each field is
    evaluated only at the points inside its ``support_box_m``: elsewhere it predicts
    exactly its floor (cost 0, or the floor itself without the baseline).
    """

    def __init__(
        self,
        fields: Sequence[VoxelKernelField],
        kappa: float = 1.0,
        baseline: bool = True,
        displaces: bool = False,
    ) -> None:
        fields = list(fields)
        for i, f in enumerate(fields):
            if not isinstance(f, VoxelKernelField) or not f.is_fitted:
                raise ValueError(f"fields: item {i} is not a fitted VoxelKernelField ({f!r})")
        self.fields = fields
        self.kappa = check_positive(kappa, "kappa", allow_zero=True)
        self.baseline = bool(baseline)
        self.displaces_m = bool(displaces)

    def cost(self, points: ArrayLike) -> FloatArray:
        """(...) non-negative cost of points (..., 3) [m, world]."""
        X, lead = _flat(points)
        total = np.zeros(len(X))
        cols = np.ascontiguousarray(X.T)  # (3, N): box tests one coordinate at a time
        lo, hi = (cols.min(axis=1), cols.max(axis=1)) if len(X) else (np.inf, -np.inf)
        for f in self.fields:  # a handful of fields, each evaluated where it may reach
            box = f.support_box_m
            if np.all(box[0] <= hi) and np.all(box[1] >= lo):
                rows = points_in_box(cols, *box)
            else:  # the box misses every point
                rows = np.zeros(0, np.intp)
            if self.baseline and rows.size == 0:
                continue  # exactly 0 everywhere
            floor = f.offset_ + self.kappa * np.sqrt(f.noise_var_ + f.weight_cov_[1, 1])
            excess = np.zeros(0)
            if rows.size:
                mean, std = f.predict(X[rows], return_std=True)
                excess = mean + self.kappa * std
                if self.baseline:
                    excess -= floor
            if self.baseline:  # exactly 0 outside the box
                total[rows] += np.maximum(excess, 0.0)
            else:  # the floor outside the box
                contrib = np.full(len(X), max(floor, 0.0))
                contrib[rows] = np.maximum(excess, 0.0)
                total += contrib
        return total.reshape(lead)

    def __repr__(self) -> str:
        return (
            f"FieldHazardCost(fields={len(self.fields)}, κ={self.kappa}, baseline={self.baseline})"
        )


class SphereKeepOutCost:
    """Keep-out spheres: cost ``inside_cost``·(1 + depth/radius) for a sample inside
    any sphere (depth = how far inside [m], deepest sphere counts), 0 outside.

    centers_m: (M, 3) [m, world]; radii_m: scalar or (M,) [m]; inside_cost: cost
    per inside sample (``np.inf`` = hard keep-out).

    The default (``KEEP_OUT_COST`` = 100 per sample, against ~1 for leaving the
    path) makes entering a sphere lose to every alternative that stays out, while a
    robot already inside (a sphere appeared around it) still has a gradient toward
    the nearest way out — with ``inf`` it could only fall back to stopping. A
    committed plan that runs into a sphere (cost ≥ the planner's ``keep_out_cost``)
    is dropped at the next check.
    """

    def __init__(
        self, centers_m: ArrayLike, radii_m: ArrayLike, inside_cost: float = KEEP_OUT_COST
    ) -> None:
        self.centers_m = as_points(centers_m, "centers_m", min_rows=0)
        self.radii_m = _per_item(radii_m, "radii_m", len(self.centers_m))
        c = float(inside_cost)
        if not c > 0:  # also refuses NaN
            raise ValueError(f"inside_cost: must be > 0 (inf allowed), got {inside_cost!r}")
        self.inside_cost = c

    def cost(self, points: ArrayLike) -> FloatArray:
        """(...) cost of points (..., 3) [m, world]."""
        X, lead = _flat(points)
        if len(self.centers_m) == 0:
            return np.zeros(lead)
        cols, r = np.ascontiguousarray(X.T), self.radii_m[:, None]
        d2 = np.zeros((len(self.centers_m), len(X)))  # (M, N), one coordinate at a time
        for k in range(3):
            e = cols[k] - self.centers_m[:, k, None]
            e *= e
            d2 += e
        depth = np.max((r - np.sqrt(d2)) / r, axis=0)  # > 0 inside
        inside = depth > 0
        out = np.zeros(len(X))
        if np.isinf(self.inside_cost):
            out[inside] = np.inf
        else:
            out[inside] = self.inside_cost * (1.0 + depth[inside])
        return out.reshape(lead)

    def __repr__(self) -> str:
        return f"SphereKeepOutCost(M={len(self.centers_m)}, inside_cost={self.inside_cost})"


class GaussianHazardCost:
    """Σ_m w_m exp(−‖x − c_m‖² / (2 σ_m²)): a soft cost around listed hazards
    (the pro-active, Language-as-Cost style term).

    centers_m: (M, 3) [m, world]; sigma_m: scalar or (M,) spread [m];
    weight: scalar or (M,) peak cost (≥ 0), e.g. a similarity score per hazard.
    """

    def __init__(self, centers_m: ArrayLike, sigma_m: ArrayLike, weight: ArrayLike = 1.0) -> None:
        self.centers_m = as_points(centers_m, "centers_m", min_rows=0)
        m = len(self.centers_m)
        self.sigma_m = _per_item(sigma_m, "sigma_m", m)
        self.weight = _per_item(weight, "weight", m, allow_zero=True)

    def cost(self, points: ArrayLike) -> FloatArray:
        """(...) cost of points (..., 3) [m, world]."""
        X, lead = _flat(points)
        if len(self.centers_m) == 0:
            return np.zeros(lead)
        d2 = np.sum((X[:, None, :] - self.centers_m[None]) ** 2, axis=2)  # (N, M)
        return (np.exp(-0.5 * d2 / self.sigma_m**2) @ self.weight).reshape(lead)

    def __repr__(self) -> str:
        return f"GaussianHazardCost(M={len(self.centers_m)})"


class SumCost:
    """Σ_i weight_i · cost_i(x) over hazard terms; weights default to 1 (≥ 0)."""

    def __init__(self, costs: Sequence[HazardCost], weights: Sequence[float] | None = None) -> None:
        self.costs = list(costs)
        for i, c in enumerate(self.costs):
            if not isinstance(c, HazardCost):
                raise ValueError(f"costs: item {i} has no cost(points) method ({c!r})")
        w = np.ones(len(self.costs)) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (len(self.costs),) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError(f"weights: need {len(self.costs)} finite values >= 0, got {weights!r}")
        self.weights = w

    def cost(self, points: ArrayLike) -> FloatArray:
        """(...) weighted sum of the terms at points (..., 3) [m, world]."""
        X = as_float_array(points, "points", last_dim=3)
        total = np.zeros(X.shape[:-1])
        for w, c in zip(self.weights, self.costs, strict=True):
            if w > 0:  # 0 · inf would be NaN
                total = total + w * np.asarray(c.cost(X), dtype=float)
        return total

    def __repr__(self) -> str:
        return f"SumCost({', '.join(map(repr, self.costs))})"


class RelaxedCost:
    """A hazard term with its soft part scaled: ``scale`` × cost(x) where the cost is
    below ``hard_at``; values at or above it (keep-out spheres, ``inf``) are kept, so
    a hard constraint stays hard. ``displaces_m`` follows the wrapped term. Used by
    the agent to relax a hazard term while the robot makes no progress."""

    def __init__(self, inner: HazardCost, scale: float, hard_at: float = KEEP_OUT_COST) -> None:
        if not isinstance(inner, HazardCost):
            raise ValueError(f"inner: has no cost(points) method ({inner!r})")
        if not (np.isfinite(scale) and 0.0 <= scale <= 1.0):
            raise ValueError(f"scale: must be in [0, 1], got {scale!r}")
        check_positive(hard_at, "hard_at")
        self.inner, self.scale, self.hard_at = inner, float(scale), float(hard_at)
        self.displaces_m = bool(getattr(inner, "displaces_m", False))

    def cost(self, points: ArrayLike) -> FloatArray:
        """(...) the wrapped cost at points (..., 3) [m, world], its soft part scaled."""
        c = np.asarray(self.inner.cost(points), dtype=float)
        return np.where(c >= self.hard_at, c, self.scale * c)

    def __repr__(self) -> str:
        return f"RelaxedCost({self.inner!r}, scale={self.scale:g})"
