"""The method registry: the six rows of Table I as named :class:`AgentConfig` s.

| name | hazard knowledge | hazard term | slow loop |
|---|---|---|---|
| ``droan-gl`` | none (geometry only) | — | off |
| ``pro-active`` | lister every 4 s on the labels in view | Gaussians at listed hazards | off |
| ``pro-active-avoid`` | same listing + clearance radius | keep-out spheres (clearance) | off |
| ``dfm2-avoid-1.5``, ``-2.5`` | experience library | keep-out spheres, R = 1.5 / 2.5 m | on |
| ``dfm2`` | experience-driven library | learned fields w·(μ + κσ) | on |
| ``dfm2-anticipative`` | lister + library | learned fields + unsettled broad priors | on |

``make_agent(name, **overrides)`` builds an :class:`ExperienceAgent` from the named
config with fields replaced — by unique leaf name as keywords
(``make_agent("dfm2", kappa=2.0)``) or by dotted path in ``overrides``
(``make_agent("dfm2", overrides={"planner.cruise_speed_mps": 1.0})``); components (an
encoder, a library, a reasoner, a lister, shape priors) go in ``components``.
``register_method(name, factory)`` adds a method: ``factory()`` returns an
:class:`AgentConfig` (its ``method`` is set to ``name``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace
from functools import partial
from typing import Any

from dfm2.agent.base import Agent
from dfm2.agent.config import AgentConfig
from dfm2.agent.dfm2_agent import ExperienceAgent
from dfm2.agent.registry import Registry

ConfigFactory = Callable[[], AgentConfig]


def _config(method: str, hazard_term: str, slow_loop: bool, **extra: Any) -> AgentConfig:
    base = AgentConfig(method=method, hazard_term=hazard_term, slow_loop=slow_loop)
    return base.with_overrides(**extra)


METHODS: Registry[ConfigFactory] = Registry(
    "method",
    {
        "droan-gl": partial(_config, "droan-gl", "none", False),
        # constants picked by the tune grid (benchmarks/tune_grid.py, docs/bench.md)
        "pro-active": partial(
            _config, "pro-active", "anticipative-gaussian", False, gaussian_weight=2.0
        ),
        "pro-active-avoid": partial(_config, "pro-active-avoid", "anticipative-sphere", False),
        "dfm2-avoid-1.5": partial(_config, "dfm2-avoid-1.5", "sphere", True, sphere_radius_m=1.5),
        "dfm2-avoid-2.5": partial(_config, "dfm2-avoid-2.5", "sphere", True, sphere_radius_m=2.5),
        "dfm2": partial(_config, "dfm2", "field", True, kappa=2.0),
        "dfm2-anticipative": partial(
            _config, "dfm2-anticipative", "anticipative-field", True, prior_weight=1.0
        ),
    },
    arg="config_factory",
)


def register_method(name: str, config_factory: ConfigFactory, *, overwrite: bool = False) -> None:
    """Make a method constructible by name; refuses to replace one unless ``overwrite``."""
    METHODS.add(name, config_factory, overwrite=overwrite)


def method_config(
    name: str, overrides: Mapping[str, Any] | None = None, **leaf_overrides: Any
) -> AgentConfig:
    """The resolved config of a registered method with ``overrides`` (dotted paths or
    unique leaf names) and keyword ``leaf_overrides`` applied."""
    config = METHODS.lookup(name)()
    if not isinstance(config, AgentConfig):
        raise ValueError(
            f"method: the factory of {name!r} returned {type(config).__name__}, not an AgentConfig"
        )
    return replace(config, method=name).with_overrides(overrides, **leaf_overrides)


def make_agent(
    name: str,
    *,
    components: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
    **leaf_overrides: Any,
) -> Agent:
    """An :class:`ExperienceAgent` for method ``name`` with config ``overrides``
    (dotted paths) and ``leaf_overrides`` (unique leaf names); ``components`` are
    passed to its constructor (encoder, library, reasoner, lister, shape_priors)."""
    config = method_config(name, overrides, **leaf_overrides)
    return ExperienceAgent(config, **dict(components or {}))
