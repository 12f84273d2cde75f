"""Typed settings of :class:`~dfm2.agent.dfm2_agent.ExperienceAgent` (one per method).

Every method of Table I is one :class:`AgentConfig`; the six built-in ones are in
:mod:`dfm2.agent.methods`. It is a tree of frozen, validated dataclasses, one per
component (:mod:`dfm2.agent.stage_configs`, and the backends' own configs)::

    AgentConfig   method, hazard_term, slow_loop, library_mode, robot, min_model_latency_s
      hazard      HazardTermConfig      built-in hazard terms (sphere radius, κ, Gaussians)
      planner     PlannerConfig         cruise speed, stall relief, goal fade
        trajectory  TrajectoryLibraryConfig  (w_hazard = 10 here)
        primitives  PrimitiveLibraryConfig
      perception  PerceptionConfig      voxels, strides, match threshold, instances
      encoder     EncoderConfig         name + that encoder's options
      monitor     MonitorConfig         calibration, detector, ring buffer
      slow        SlowLoopConfig        event windows, candidates, localisation
      fit         FitConfig             kernel field, target, fit modes, acceptance
        field       KernelFieldConfig
      transfer    TransferConfig        fields on instances, online learning
      reasoner    ReasonerConfig        name + options + simulated latency
      lister      ListerConfig          name + options + latency + period

:meth:`AgentConfig.to_dict` is the resolved config a run writes beside its results;
:meth:`AgentConfig.from_dict` rebuilds it exactly. :meth:`AgentConfig.with_overrides`
takes dotted paths (``{"planner.cruise_speed_mps": 1.0}``) and leaf names that are
unique in the tree (``kappa=2.0``); the former flat names of fields that moved under
another name (``reasoner_latency_s``, ``lister_latency_s``,
``anticipative_period_s``) still work (:data:`FORMER_NAMES`). Units: metres,
seconds, the monitored signal's unit (metres of tracking error) for ν.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from dfm2._checks import check_number_fields
from dfm2.agent.config_tree import apply_overrides, check_types, config_from_dict, config_to_dict
from dfm2.agent.hazard_terms import HazardTerm, hazard_term_class
from dfm2.agent.stage_configs import (
    FitConfig,
    HazardTermConfig,
    MonitorConfig,
    PerceptionConfig,
    PlannerConfig,
    SlowLoopConfig,
    TransferConfig,
)
from dfm2.perception import EncoderConfig
from dfm2.reasoning.config import ListerConfig, ReasonerConfig

LIBRARY_MODES = ("fresh", "carry")

FORMER_NAMES: dict[str, str] = {
    "reasoner_latency_s": "reasoner.latency_s",
    "lister_latency_s": "lister.latency_s",
    "anticipative_period_s": "lister.period_s",
}
"""Flat names of the former AgentConfig whose field now has another leaf name."""

_SECTIONS = {
    "hazard": HazardTermConfig,
    "planner": PlannerConfig,
    "perception": PerceptionConfig,
    "encoder": EncoderConfig,
    "monitor": MonitorConfig,
    "slow": SlowLoopConfig,
    "fit": FitConfig,
    "transfer": TransferConfig,
    "reasoner": ReasonerConfig,
    "lister": ListerConfig,
}


@dataclass(frozen=True)
class AgentConfig:
    """What one method does (module docstring for the tree, docs/agent.md for why).

    method: name written into summaries.
    hazard_term: the registered :class:`~dfm2.agent.hazard_terms.HazardTerm` that
        builds the planner's hazard cost (:data:`~dfm2.agent.HAZARD_TERMS`; add one
        with ``register_hazard_term``). Built in: ``"none"`` (droan-gl), ``"field"``
        (dfm2: w·(μ + κσ) of every instance's transferred field), ``"sphere"``
        (dfm2-avoid-R: keep-out spheres around the matched voxels),
        ``"anticipative-gaussian"`` (pro-active: Gaussians at the listed hazards'
        centroids), ``"anticipative-sphere"`` (pro-active-avoid: keep-out spheres of
        the listed clearance), ``"anticipative-field"`` (dfm2-anticipative: learned
        fields plus broad priors at the listed hazards experience has not settled).
    slow_loop: learn from events (detector → reasoner → localisation → field fit →
        library). Off for droan-gl and the pro-active baselines.
    library_mode: ``"fresh"`` (empty library at every ``reset``) or ``"carry"``.
    robot: embodiment named in narratives.
    min_model_latency_s: floor [s] on a *measured* reasoner / lister latency (the
        offline stand-ins answer in milliseconds of wall time, which would make the
        simulated VLM instant and the run depend on the machine's load).
    hazard, planner, perception, encoder, monitor, slow, fit, transfer, reasoner,
        lister: the components' configs (module docstring).
    """

    method: str = "dfm2"
    hazard_term: str = "field"
    slow_loop: bool = True
    library_mode: str = "fresh"
    robot: str = "quadrotor"
    min_model_latency_s: float = 1.0
    hazard: HazardTermConfig = field(default_factory=HazardTermConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    monitor: MonitorConfig = field(default_factory=MonitorConfig)
    slow: SlowLoopConfig = field(default_factory=SlowLoopConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    transfer: TransferConfig = field(default_factory=TransferConfig)
    reasoner: ReasonerConfig = field(default_factory=ReasonerConfig)
    lister: ListerConfig = field(default_factory=ListerConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or not self.method.strip():
            raise ValueError(f"method: must be a non-empty string, got {self.method!r}")
        hazard_term_class(self.hazard_term)
        if not isinstance(self.slow_loop, bool):
            raise ValueError(f"slow_loop: must be True or False, got {self.slow_loop!r}")
        if self.library_mode not in LIBRARY_MODES:
            raise ValueError(
                f"library_mode: must be one of {LIBRARY_MODES}, got {self.library_mode!r}"
            )
        if not isinstance(self.robot, str) or not self.robot.strip():
            raise ValueError(f"robot: must be a non-empty string, got {self.robot!r}")
        check_number_fields(self, ("min_model_latency_s",))
        check_types(self, _SECTIONS)

    @property
    def term_class(self) -> type[HazardTerm]:
        """The registered :class:`~dfm2.agent.hazard_terms.HazardTerm` of ``hazard_term``."""
        return hazard_term_class(self.hazard_term)

    @property
    def anticipative(self) -> bool:
        """Whether the method lists hazards pre-emptively (its term ``uses_lister``)."""
        return self.term_class.uses_lister

    @property
    def needs_perception(self) -> bool:
        """Whether camera frames are encoded (the term needs them, or the slow loop)."""
        return self.term_class.needs_perception() or self.slow_loop

    def with_overrides(
        self, overrides: Mapping[str, Any] | None = None, **leaf_overrides: Any
    ) -> AgentConfig:
        """A copy with fields replaced: ``overrides`` maps dotted paths (or unique leaf
        names) to values, keywords are unique leaf names; an unknown or ambiguous name
        raises ``ValueError`` listing the candidates."""
        merged = {**dict(overrides or {}), **leaf_overrides}
        return apply_overrides(self, merged, FORMER_NAMES)

    def to_dict(self) -> dict[str, Any]:
        """The resolved config as nested plain JSON-able values (tuples become lists)."""
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AgentConfig:
        """The config :meth:`to_dict` wrote (absent keys: defaults; unknown keys are
        refused by dotted name)."""
        return config_from_dict(cls, data)


def simulated_latency_s(
    measured_s: float, fixed_s: float | None, floor_s: float, *, measured_is_latency: bool = True
) -> float:
    """Sim time [s] until a reasoner / lister answer takes effect: ``fixed_s`` when
    set, else the measured wall time but at least ``floor_s``; a backend whose wall time
    is not a model's latency (an offline stand-in: ``measured_is_latency`` False) gets
    ``floor_s``, so the run does not depend on the machine's load."""
    if fixed_s is not None:
        return float(fixed_s)
    return max(float(measured_s) if measured_is_latency else 0.0, float(floor_s))
