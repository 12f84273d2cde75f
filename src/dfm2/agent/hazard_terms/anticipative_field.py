"""``anticipative-field`` (``dfm2-anticipative``): anticipate like pro-active, then let
experience settle each anticipated hazard.

The lister's grounded hazards enter as broad, uncertain priors — one Gaussian per
listed hazard, σ = clearance × ``prior_sigma_per_clearance``, peak ``prior_weight`` ×
the lister's confidence (weaker and wider than pro-active's) — beside dfm2's learned
fields w·(μ + κσ). Experience settles them:

* **confirmed** — the robot is pushed near it: the slow loop learns its field as for
  ``dfm2``; once a learned instance's voxels lie within ``prior_supersede_m`` of the
  prior, the prior is dropped and the learned field takes over;
* **cleared** — the robot passed within ``prior_clear_radius_m`` (horizontally) of it
  with ν below θ all the while (a switched-off fan, a parked forklift): its
  description gets no prior again, in this mission and in the agent's later ones;
* **pending** — neither yet: the prior stays.

So the first fan of a mission is met with pro-active's caution but not its
conservatism everywhere, and a decoy costs at most one cautious pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.agent.hazard_terms.base import HazardContext, HazardTerm
from dfm2.agent.hazard_terms.costs import field_cost, gaussian_cost
from dfm2.planning import HazardCost, SumCost


@dataclass
class _Visit:
    """A pending prior's passage: inside its clearing radius now, and the peak ν/θ
    felt while inside."""

    description: str
    centroid_m: NDArray[np.float64]
    inside: bool = False
    peak_ratio: float = 0.0


class AnticipativeFieldTerm(HazardTerm):
    """Learned fields plus the priors experience has not settled (module docstring)."""

    uses_library = True
    uses_fields = True
    uses_lister = True
    observes = True

    def __init__(self, config) -> None:
        super().__init__(config)
        self.cleared: set[str] = set()  # descriptions passed without harm
        self._pending: list[_Visit] = []
        self._last_t = -np.inf

    def build(self, ctx: HazardContext) -> HazardCost | None:
        h = self.config.hazard
        learned = field_cost(ctx.fields(), h.kappa)
        voxels = [tr.centers_m for tr in ctx.tracks if len(tr.centers_m)]
        learned_m = np.concatenate(voxels) if voxels else np.zeros((0, 3))
        old = {(v.description, tuple(np.round(v.centroid_m, 1))): v for v in self._pending}
        priors, pending = [], []
        for tr, entry in ctx.listed:
            if entry.description in self.cleared:
                continue
            c = np.asarray(tr.centroid_m, dtype=float)
            if len(learned_m):
                gap = float(np.min(np.linalg.norm(learned_m - c, axis=1)))
                if gap <= h.prior_supersede_m:
                    continue  # experience has learned it: its field takes over
            priors.append((tr, entry))
            key = (entry.description, tuple(np.round(c, 1)))
            pending.append(old.get(key, _Visit(entry.description, c)))
        self._pending = pending
        prior = gaussian_cost(
            [tr for tr, _ in priors],
            [h.prior_sigma_per_clearance * e.clearance_m for _, e in priors],
            [h.prior_weight * e.confidence for _, e in priors],
        )
        costs = [c for c in (learned, prior) if c is not None]
        if not costs:
            return None
        return costs[0] if len(costs) == 1 else SumCost(costs)

    def observe(
        self, t_s: float, position_m: NDArray[np.float64], nu: float, threshold: float
    ) -> bool:
        if t_s < self._last_t:  # a new mission: its priors are listed afresh
            self._pending = []
        self._last_t = t_s
        if not self._pending or not threshold > 0:
            return False
        xy = np.asarray(position_m, dtype=float)[:2]
        radius = self.config.hazard.prior_clear_radius_m
        changed = False
        for v in self._pending:
            inside = float(np.linalg.norm(xy - v.centroid_m[:2])) <= radius
            if inside:
                v.peak_ratio = max(v.peak_ratio, float(nu) / threshold)
            elif v.inside and v.peak_ratio < 1.0:  # passed it, never pushed past θ
                self.cleared.add(v.description)
                changed = True
            elif v.inside:
                v.peak_ratio = 0.0  # pushed: the slow loop's business; a later pass may clear
            v.inside = inside
        if changed:
            self._pending = [v for v in self._pending if v.description not in self.cleared]
        return changed
