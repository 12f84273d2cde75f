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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, TypeVar

from dfm2._checks import check_number_fields
from dfm2.reasoning.base import CauseReasoner, HazardLister
from dfm2.reasoning.vlm_registry import (
    HAZARD_LISTERS,
    LISTER_OPTIONS,
    REASONER_OPTIONS,
    REASONERS,
    make_hazard_lister,
    make_reasoner,
)

B = TypeVar("B", CauseReasoner, HazardLister)


def _resolve_options(cfg: Any, table: dict[str, type], known: dict[str, Any]) -> None:
    section = cfg._section
    if cfg.name not in known:
        raise ValueError(f"{section}.name: unknown {cfg.name!r}; known: {sorted(known)}")
    kind = table.get(cfg.name)
    if cfg.options is None and kind is not None:
        with contextlib.suppress(TypeError, ValueError):  # a VLM's has no default model
            object.__setattr__(cfg, "options", kind())
    elif cfg.options is not None and (kind is None or not isinstance(cfg.options, kind)):
        want = "no options" if kind is None else f"a {kind.__name__}"
        got = type(cfg.options).__name__
        raise ValueError(f"{section}.options: {cfg.name!r} takes {want}, got {got}")
    what = "None or a finite number"
    check_number_fields(cfg, ("latency_s",), optional=True, what=what, prefix=f"{section}.")


class _BackendChoice(Generic[B]):
    """What :class:`ReasonerConfig` and :class:`ListerConfig` share: ``name`` picks a
    factory of ``_factories``, ``options`` must be the dataclass ``_option_types``
    holds for it (filled with its defaults when None and it has them), ``latency_s``
    is None or a finite number >= 0; errors name ``<_section>.<field>``."""

    _section: ClassVar[str]
    _factories: ClassVar[dict[str, Any]]
    _option_types: ClassVar[dict[str, type]]
    _make: ClassVar[Callable[..., Any]]

    def __post_init__(self) -> None:
        _resolve_options(self, self._option_types, self._factories)

    @classmethod
    def options_type_for(cls, name: str) -> type | None:
        """The options dataclass registered for backend ``name`` (None: none)."""
        return cls._option_types.get(name)

    def build(self) -> B:
        """The backend: ``make(name, options)`` (no options: ``make(name)``), ``make``
        being :func:`make_reasoner` or :func:`make_hazard_lister`."""
        name, options = self.name, self.options  # type: ignore[attr-defined]
        return self._make(name) if options is None else self._make(name, options)


@dataclass(frozen=True)
class ReasonerConfig(_BackendChoice[CauseReasoner]):
    """name: a registered cause reasoner; options: its typed config (module
    docstring); latency_s: simulated time [s] between the slow loop receiving an event
    and its result taking effect (None: the answer's measured latency, floored by
    the agent's ``min_model_latency_s``)."""

    _section: ClassVar[str] = "reasoner"
    _factories: ClassVar[dict[str, Any]] = REASONERS
    _option_types: ClassVar[dict[str, type]] = REASONER_OPTIONS
    _make: ClassVar[Callable[..., Any]] = staticmethod(make_reasoner)
    name: str = "offline"
    options: Any = None
    latency_s: float | None = None


@dataclass(frozen=True)
class ListerConfig(_BackendChoice[HazardLister]):
    """name: a registered anticipative hazard lister; options: its typed config;
    latency_s: as :class:`ReasonerConfig`'s; period_s: the pro-active baselines ask it
    every this many seconds [s] of sim time."""

    _section: ClassVar[str] = "lister"
    _factories: ClassVar[dict[str, Any]] = HAZARD_LISTERS
    _option_types: ClassVar[dict[str, type]] = LISTER_OPTIONS
    _make: ClassVar[Callable[..., Any]] = staticmethod(make_hazard_lister)
    name: str = "offline"
    options: Any = None
    latency_s: float | None = None
    period_s: float = 4.0

    def __post_init__(self) -> None:
        super().__post_init__()
        check_number_fields(self, ("period_s",), strict=True, prefix="lister.")
