"""The DFM2 agent (paper §IV, §V): fast loop, slow loop and the methods of Table I.

* :class:`ExperienceAgent` — one agent class for every method, behaviour from an
  :class:`AgentConfig`.
* :data:`METHODS`, :func:`make_agent`, :func:`register_method` — the registry of the
  six compared methods (``droan-gl``, ``pro-active``, ``pro-active-avoid``,
  ``dfm2-avoid-1.5``, ``dfm2-avoid-2.5``, ``dfm2``).
* :data:`HAZARD_TERMS`, :func:`register_hazard_term`, :class:`HazardTerm` — what
  enters the planner's hazard cost, one registered strategy per name.

See docs/agent.md for the loops, the latency model and the ν definition.
"""

from dfm2.agent.base import Agent, MissionSpec
from dfm2.agent.config import LIBRARY_MODES, AgentConfig
from dfm2.agent.dfm2_agent import ExperienceAgent
from dfm2.agent.hazard_terms import HAZARD_TERMS, HazardContext, HazardTerm, register_hazard_term
from dfm2.agent.methods import METHODS, make_agent, method_config, register_method

__all__ = [
    "HAZARD_TERMS",
    "LIBRARY_MODES",
    "METHODS",
    "Agent",
    "AgentConfig",
    "ExperienceAgent",
    "HazardContext",
    "HazardTerm",
    "MissionSpec",
    "make_agent",
    "method_config",
    "register_hazard_term",
    "register_method",
]
