"""Typed choices of a cause reasoner and a hazard lister, with their options.

:class:`ReasonerConfig` and :class:`ListerConfig` name a registered backend
(:mod:`dfm2.reasoning.vlm_registry`) and hold its typed options — the dataclass it
was registered with: :class:`~dfm2.reasoning.offline.OfflineReasonerConfig` /
:class:`~dfm2.reasoning.offline.OfflineListerConfig` for ``"offline"``,
:class:`~dfm2.reasoning.vlm_config.VlmConfig` for ``"openai"``, ``"anthropic"`` and
``"gemini"`` (None there: the backend's own defaults, its model and key variable).
They also carry how an agent uses the backend: the simulated latency of its answers
(``latency_s``; None: the measured one) and, for the lister, how often it is asked.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, TypeVar

from dfm2._checks import check_number_fields
from dfm2.reasoning.base import CauseReasoner, HazardLister
from dfm2.reasoning.vlm_registry import LISTER_REGISTRY, REASONER_REGISTRY, BackendRegistry

B = TypeVar("B", CauseReasoner, HazardLister)


@dataclass(frozen=True)
class _BackendChoice(Generic[B]):
    """What :class:`ReasonerConfig` and :class:`ListerConfig` share: ``name`` picks a
    backend of ``_registry``, ``options`` must be the dataclass registered with it
    (filled with its defaults when None and it has them), ``latency_s`` is None or a
    finite number >= 0; errors name ``<_section>.<field>``."""

    _section: ClassVar[str]
    _registry: ClassVar[BackendRegistry]
    name: str = "offline"
    options: Any = None
    latency_s: float | None = None

    def __post_init__(self) -> None:
        section, known = self._section, self._registry.factories
        if self.name not in known:
            raise ValueError(f"{section}.name: unknown {self.name!r}; known: {sorted(known)}")
        kind = self.options_type_for(self.name)
        if self.options is None and kind is not None:
            with contextlib.suppress(TypeError, ValueError):  # a VLM's has no default model
                object.__setattr__(self, "options", kind())
        elif self.options is not None and (kind is None or not isinstance(self.options, kind)):
            want = "no options" if kind is None else f"a {kind.__name__}"
            got = type(self.options).__name__
            raise ValueError(f"{section}.options: {self.name!r} takes {want}, got {got}")
        what = "None or a finite number"
        check_number_fields(self, ("latency_s",), optional=True, what=what, prefix=f"{section}.")

    @classmethod
    def options_type_for(cls, name: str) -> type | None:
        """The options dataclass registered for backend ``name`` (None: none)."""
        return cls._registry.options.get(name)

    def build(self) -> B:
        """The backend: :func:`make_reasoner` / :func:`make_hazard_lister` of ``name``
        and ``options`` (no options: of ``name`` alone)."""
        if self.options is None:
            return self._registry.make(self.name)
        return self._registry.make(self.name, self.options)


@dataclass(frozen=True)
class ReasonerConfig(_BackendChoice[CauseReasoner]):
    """name: a registered cause reasoner; options: its typed config (module
    docstring); latency_s: simulated time [s] between the slow loop receiving an event
    and its result taking effect (None: the answer's measured latency, floored by
    the agent's ``min_model_latency_s``)."""

    _section: ClassVar[str] = "reasoner"
    _registry: ClassVar[BackendRegistry] = REASONER_REGISTRY


@dataclass(frozen=True)
class ListerConfig(_BackendChoice[HazardLister]):
    """name: a registered anticipative hazard lister; options: its typed config;
    latency_s: as :class:`ReasonerConfig`'s; period_s: the pro-active baselines ask it
    every this many seconds [s] of sim time."""

    _section: ClassVar[str] = "lister"
    _registry: ClassVar[BackendRegistry] = LISTER_REGISTRY
    period_s: float = 4.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_number_fields(self, ("period_s",), strict=True, prefix="lister.")
