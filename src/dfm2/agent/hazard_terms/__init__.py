"""Hazard terms: what enters the shared planner's hazard cost, one strategy per name.

* :class:`HazardTerm`, :class:`HazardContext` — the interface (:mod:`.base`).
* :data:`HAZARD_TERMS`, :func:`register_hazard_term` — the registry; the five terms
  of Table I (``none``, ``field``, ``sphere``, ``anticipative-gaussian``,
  ``anticipative-sphere``) and dfm2-anticipative's ``anticipative-field`` are
  registered on import (:mod:`.builtin`).
* :func:`field_cost`, :func:`sphere_cost`, :func:`gaussian_cost`,
  :func:`thin_points` — the cost builders they share (:mod:`.costs`).

docs/extending.md adds a term and a method from outside dfm2.
"""

from dfm2.agent.hazard_terms.base import (
    HAZARD_TERMS,
    HazardContext,
    HazardTerm,
    hazard_term_class,
    register_hazard_term,
)
from dfm2.agent.hazard_terms.builtin import register_builtin_hazard_terms
from dfm2.agent.hazard_terms.costs import field_cost, gaussian_cost, sphere_cost, thin_points

register_builtin_hazard_terms()

__all__ = [
    "HAZARD_TERMS",
    "HazardContext",
    "HazardTerm",
    "field_cost",
    "gaussian_cost",
    "hazard_term_class",
    "register_hazard_term",
    "sphere_cost",
    "thin_points",
]
