"""The hazard terms of Table I (DESIGN.md "Methods compared") and dfm2-anticipative's,
registered by name.

* ``none`` (droan-gl): geometry only.
* ``field`` (dfm2): :class:`~dfm2.planning.FieldHazardCost` over the transferred
  field of every tracked instance — w·(μ + κσ) above each field's floor.
* ``sphere`` (dfm2-avoid-R): keep-out spheres of the fixed radius R
  (``config.hazard.sphere_radius_m``) around the instances' matched voxels.
* ``anticipative-sphere`` (pro-active-avoid): the same spheres around the grounded
  listed hazards, with the clearance radius the lister gave each. Both keep-outs
  shrink to stay passable beside or over their object and skip instances of fewer
  than ``hazard.keep_out_min_voxels`` voxels (:func:`keep_outs`).
* ``anticipative-gaussian`` (pro-active, Language-as-Cost style): one Gaussian per
  grounded listed hazard at its voxels' centroid, σ = clearance × scale, peak =
  weight × the lister's confidence.
* ``anticipative-field`` (dfm2-anticipative, beyond the paper): dfm2's learned fields
  plus broad priors around the listed hazards experience has not settled
  (:mod:`dfm2.agent.hazard_terms.anticipative_field`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dfm2.agent.hazard_map import InstanceTrack
from dfm2.agent.hazard_terms.anticipative_field import AnticipativeFieldTerm
from dfm2.agent.hazard_terms.base import (
    HAZARD_TERMS,
    HazardContext,
    HazardTerm,
    register_hazard_term,
)
from dfm2.agent.hazard_terms.costs import field_cost, gaussian_cost, sphere_cost
from dfm2.agent.hazard_terms.passage import passable_radii
from dfm2.planning import HazardCost


class NoHazardTerm(HazardTerm):
    """Geometry only (droan-gl)."""

    builds_cost = False

    def build(self, ctx: HazardContext) -> HazardCost | None:
        return None


class FieldTerm(HazardTerm):
    """Learned fields, w·(μ + κσ) (dfm2)."""

    uses_library = True
    uses_fields = True

    def build(self, ctx: HazardContext) -> HazardCost | None:
        return field_cost(ctx.fields(), self.config.hazard.kappa)


def keep_outs(
    config: Any, ctx: HazardContext, tracks: Sequence[InstanceTrack], radii_m: Sequence[float]
) -> HazardCost | None:
    """Keep-out spheres of ``radii_m`` around ``tracks``' voxels, under the config's
    ``hazard.keep_out_*`` rules: small instances dropped, radii made passable (when the
    context has the planner's map and path)."""
    h, traj = config.hazard, config.planner.trajectory
    pairs = zip(tracks, radii_m, strict=True)
    kept = [(tr, r) for tr, r in pairs if len(tr.centers_m) >= h.keep_out_min_voxels]
    if not kept:
        return None
    radii = np.array([r for _, r in kept], dtype=float)
    if h.keep_out_passable and ctx.occupancy is not None and ctx.reference is not None:
        radii = passable_radii(
            [tr for tr, _ in kept],
            radii,
            ctx.occupancy,
            ctx.reference,
            passage_m=2.0 * (traj.robot_radius_m + traj.safety_margin_m),
            max_altitude_m=traj.max_altitude_m,
        )
    kept = [(tr, r) for (tr, _), r in zip(kept, radii, strict=True) if r > 0]
    return sphere_cost([tr for tr, _ in kept], [r for _, r in kept], h.sphere_cell_m)


class SphereTerm(HazardTerm):
    """Keep-out spheres of a fixed radius around matched voxels (dfm2-avoid-R)."""

    uses_library = True

    def build(self, ctx: HazardContext) -> HazardCost | None:
        radius = self.config.hazard.sphere_radius_m
        return keep_outs(self.config, ctx, ctx.tracks, [radius] * len(ctx.tracks))


class ListedSphereTerm(HazardTerm):
    """Keep-out spheres of the listed clearance around listed hazards (pro-active-avoid)."""

    uses_lister = True

    def build(self, ctx: HazardContext) -> HazardCost | None:
        tracks = [tr for tr, _ in ctx.listed]
        return keep_outs(self.config, ctx, tracks, [e.clearance_m for _, e in ctx.listed])


class ListedGaussianTerm(HazardTerm):
    """Gaussians at the listed hazards' centroids (pro-active)."""

    uses_lister = True

    def build(self, ctx: HazardContext) -> HazardCost | None:
        h = self.config.hazard
        tracks = [tr for tr, _ in ctx.listed]
        sig = [h.gaussian_sigma_per_clearance * e.clearance_m for _, e in ctx.listed]
        w = [h.gaussian_weight * e.confidence for _, e in ctx.listed]
        return gaussian_cost(tracks, sig, w)


BUILTIN_HAZARD_TERMS: dict[str, type[HazardTerm]] = {
    "none": NoHazardTerm,
    "field": FieldTerm,
    "sphere": SphereTerm,
    "anticipative-gaussian": ListedGaussianTerm,
    "anticipative-sphere": ListedSphereTerm,
    "anticipative-field": AnticipativeFieldTerm,
}


def register_builtin_hazard_terms() -> None:
    """Register the built-in terms (idempotent; a user's override is kept)."""
    for name, cls in BUILTIN_HAZARD_TERMS.items():
        if name not in HAZARD_TERMS:
            register_hazard_term(name, cls)
