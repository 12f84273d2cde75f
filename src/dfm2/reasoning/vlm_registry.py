"""Name → factory registries of the VLM cause reasoners and hazard listers.

Factories import their SDK only when called, so ``import dfm2.reasoning`` works
without the ``vlm`` extra; a missing SDK is reported by :func:`make_reasoner`
with the install hint. Other reasoners (the offline one) register with
:func:`register_reasoner` / :func:`register_hazard_lister`, optionally naming the
config dataclass their factory takes as its first argument (``options=``), which is
what :class:`~dfm2.reasoning.config.ReasonerConfig` stores for that name.

    reasoner = make_reasoner("openai", model="gpt-4o-mini")
    reasoner.check()  # clear error naming OPENAI_API_KEY if it is unset
    attribution = reasoner.infer(experience)
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from dfm2.reasoning.base import CauseReasoner, HazardLister
from dfm2.reasoning.vlm_common import VlmBackend, VlmConfig

ReasonerFactory = Callable[..., CauseReasoner]
HazardListerFactory = Callable[..., HazardLister]

_VLM_CLASSES = {
    "openai": ("dfm2.reasoning.vlm_openai", "OpenAIReasoner", "openai"),
    "anthropic": ("dfm2.reasoning.vlm_anthropic", "AnthropicReasoner", "anthropic"),
    "gemini": ("dfm2.reasoning.vlm_gemini", "GeminiReasoner", "google-genai"),
}


def vlm_class(name: str) -> type[VlmBackend]:
    """The backend class registered as ``name`` (imports its SDK)."""
    module, cls, package = _VLM_CLASSES[name]
    try:
        return getattr(importlib.import_module(module), cls)
    except ImportError as exc:
        raise ImportError(
            f"reasoner {name!r} needs the {package!r} package: pip install 'dfm2[vlm]' ({exc})"
        ) from exc


def _vlm_factory(name: str) -> Callable[..., VlmBackend]:
    def make(config: VlmConfig | None = None, **overrides: Any) -> VlmBackend:
        """``config`` (default: the backend's) with ``overrides`` of VlmConfig fields;
        ``sleep=`` goes to the backend."""
        cls = vlm_class(name)
        sleep = overrides.pop("sleep", None)
        cfg = (
            replace(config, **overrides) if config is not None else cls.default_config(**overrides)
        )
        return cls(cfg) if sleep is None else cls(cfg, sleep=sleep)

    make.__name__ = f"make_{name}"
    return make


@dataclass(frozen=True, eq=False)
class BackendRegistry:
    """One kind of backend (``kind``: "reasoner", "hazard lister") by name: its
    factories and, for each factory that takes one, its options dataclass. The two
    tables are the module's public dicts (:data:`REASONERS`, :data:`REASONER_OPTIONS`,
    …), changed in place."""

    kind: str
    factories: dict[str, Callable[..., Any]]
    options: dict[str, type]

    def register(
        self, name: str, factory: Callable[..., Any], options: type | None, overwrite: bool
    ) -> None:
        """Add ``factory`` as ``name``; refuses an existing name unless ``overwrite``."""
        if name in self.factories and not overwrite:
            raise ValueError(f"{self.kind} {name!r} is already registered")
        self.factories[name] = factory
        if options is None:
            self.options.pop(name, None)
        else:
            self.options[name] = options

    def make(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """``factories[name](*args, **kwargs)``; an unknown name lists the known ones."""
        if name not in self.factories:
            known = ", ".join(sorted(self.factories))
            raise KeyError(f"unknown {self.kind} {name!r}; known: {known}")
        return self.factories[name](*args, **kwargs)


REASONERS: dict[str, ReasonerFactory] = {name: _vlm_factory(name) for name in _VLM_CLASSES}
HAZARD_LISTERS: dict[str, HazardListerFactory] = {name: _vlm_factory(name) for name in _VLM_CLASSES}
REASONER_OPTIONS: dict[str, type] = {name: VlmConfig for name in _VLM_CLASSES}
LISTER_OPTIONS: dict[str, type] = {name: VlmConfig for name in _VLM_CLASSES}
REASONER_REGISTRY = BackendRegistry("reasoner", REASONERS, REASONER_OPTIONS)
LISTER_REGISTRY = BackendRegistry("hazard lister", HAZARD_LISTERS, LISTER_OPTIONS)


def register_reasoner(
    name: str,
    factory: ReasonerFactory,
    *,
    options: type | None = None,
    overwrite: bool = False,
) -> None:
    """Add a cause reasoner (``options``: the config dataclass ``factory`` takes first;
    None: it takes none); refuses to replace an existing name unless ``overwrite``."""
    REASONER_REGISTRY.register(name, factory, options, overwrite)


def register_hazard_lister(
    name: str,
    factory: HazardListerFactory,
    *,
    options: type | None = None,
    overwrite: bool = False,
) -> None:
    """Add a hazard lister (``options`` as for :func:`register_reasoner`); refuses to
    replace an existing name unless ``overwrite``."""
    LISTER_REGISTRY.register(name, factory, options, overwrite)


def make_reasoner(name: str, *args: Any, **kwargs: Any) -> CauseReasoner:
    """Build the reasoner registered as ``name``; unknown names list the known ones."""
    return REASONER_REGISTRY.make(name, *args, **kwargs)


def make_hazard_lister(name: str, *args: Any, **kwargs: Any) -> HazardLister:
    """Build the hazard lister registered as ``name``; unknown names list the known ones."""
    return LISTER_REGISTRY.make(name, *args, **kwargs)


def _register_offline() -> None:
    from dfm2.reasoning.offline import (
        OfflineCauseReasoner,
        OfflineHazardLister,
        OfflineListerConfig,
        OfflineReasonerConfig,
    )

    register_reasoner("offline", OfflineCauseReasoner, options=OfflineReasonerConfig)
    register_hazard_lister("offline", OfflineHazardLister, options=OfflineListerConfig)


_register_offline()
