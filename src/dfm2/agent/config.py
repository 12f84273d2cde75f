"""Typed settings of :class:`~dfm2.agent.dfm2_agent.ExperienceAgent` (one per method).

Every method of Table I is one :class:`AgentConfig`; the six built-in ones are in
:mod:`dfm2.agent.methods`. :meth:`AgentConfig.to_dict` is the resolved config a run
writes beside its results. Units: metres, seconds, the monitored signal's unit
(metres of tracking error) for ν.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from dataclasses import field as dc_field
from typing import Any

from dfm2.agent.hazard_terms import HazardTerm, hazard_term_class
from dfm2.agent.targets import FIT_TARGETS
from dfm2.disturbance import KernelFieldConfig
from dfm2.perception import HotspotConfig

LIBRARY_MODES = ("fresh", "carry")
FIT_POSITIONS = ("plan", "observed")

_POSITIVE = (
    "sphere_radius_m",
    "sphere_cell_m",
    "voxel_size_m",
    "anticipative_period_s",
    "gaussian_sigma_per_clearance",
    "track_radius_m",
    "online_radius_m",
    "fallback_threshold_m",
    "max_range_m",
    "peak_window_s",
    "max_cause_distance_m",
    "min_event_peak_ratio",
    "max_cause_extent_m",
    "stall_progress_m",
    "cruise_speed_mps",
)
_NON_NEGATIVE = (
    "kappa",
    "w_hazard",
    "gaussian_weight",
    "calibration_warmup_s",
    "min_threshold_m",
    "min_z_spread_m",
    "min_reach_ratio",
    "min_fit_r2",
    "min_field_excess",
    "event_pre_onset_s",
    "event_post_offset_s",
    "fit_window_pre_s",
    "detector_min_duration_s",
    "detector_merge_gap_s",
    "stall_window_s",
    "goal_fade_radius_m",
    "online_sample_spacing_m",
    "instance_spread",
    "min_model_latency_s",
)
_COUNTS = (
    "occupancy_pixel_stride",
    "semantic_pixel_stride",
    "perception_every",
    "instances_every",
    "min_instance_voxels",
    "candidate_stride",
    "localisation_frames",
    "min_free_fit_samples",
    "online_writeback_samples",
    "buffer_max_frames",
)


@dataclass(frozen=True)
class AgentConfig:
    """What one method does (see docs/agent.md).

    method: name written into summaries.
    hazard_term: the registered :class:`~dfm2.agent.hazard_terms.HazardTerm` that
        builds the planner's hazard cost (:data:`HAZARD_TERMS`; add one with
        ``register_hazard_term``). Built in: ``"none"`` (droan-gl),
        ``"field"`` (dfm2: w·(μ + κσ) of every instance's transferred field),
        ``"sphere"`` (dfm2-avoid-R: keep-out spheres of ``sphere_radius_m`` around
        the matched voxels), ``"anticipative-gaussian"`` (pro-active: Gaussians at
        the centroids of listed hazards), ``"anticipative-sphere"`` (pro-active-avoid:
        keep-out spheres of the listed clearance around the listed hazards' voxels).
    slow_loop: learn from events (detector → reasoner → localisation → field fit →
        library). Off for droan-gl and the pro-active baselines.
    sphere_radius_m: fixed keep-out radius of ``"sphere"`` [m].
    sphere_cell_m: matched voxels are thinned to one sphere per cell of this edge [m]
        (the union of spheres changes by at most cell·√3/2).
    kappa, w_hazard: κ of μ + κσ and the planner's hazard weight w.
    encoder, encoder_options: dense language encoder (``make_encoder`` name, options).
    reasoner, reasoner_options: cause reasoner (``make_reasoner`` name, options).
    reasoner_latency_s: simulated time [s] between the slow loop receiving an event
        and its result taking effect; None = the Attribution's measured latency, but
        at least ``min_model_latency_s``.
    lister, lister_options, lister_latency_s: the anticipative hazard lister and its
        latency (None = measured, at least ``min_model_latency_s``), for the
        pro-active baselines.
    min_model_latency_s: floor [s] on a *measured* reasoner / lister latency. The
        offline stand-ins answer in milliseconds of wall time, which would make the
        simulated VLM instant and the run depend on the machine's load; a hosted VLM
        call with an image takes a second or more. A slower backend keeps its own
        measured latency.
    anticipative_period_s: listing period of the pro-active baselines [s].
    gaussian_sigma_per_clearance, gaussian_weight: pro-active Gaussians have σ =
        clearance × this and peak = weight × the lister's confidence.
    match_threshold: cosine similarity at which a feature cell matches a library
        entry (hotspots, map instances).
    voxel_size_m: semantic and occupancy voxel edge [m]; max_range_m: depth used [m].
    occupancy_pixel_stride, semantic_pixel_stride: back-projection strides [px].
    perception_every: encode every k-th camera frame; instances_every: re-extract
        hazard instances every k-th encoded frame.
    min_instance_voxels: smallest instance; track_radius_m: an instance within this
        distance of last refresh's instance of the same entry is the same object.
    library_mode: ``"fresh"`` (empty library at every :meth:`reset`) or ``"carry"``.
    merge_similarity: an event whose cause embedding is this similar to an entry
        merges into it (and refines its field) instead of adding a new entry.
    calibration_warmup_s: ν is ignored this long after the start of the calibration
        flight and of the mission (the drone lags its plan while accelerating).
    fallback_threshold_m: θ when calibration is impossible (too few samples).
    min_threshold_m: θ is at least this [m] (``CalibrationConfig.min_threshold``):
        5 cm, the still-air tracking accuracy of a small quadrotor on a visual-
        inertial pose estimate. The simulator has no estimation noise, and with
        its exact velocity-loop model the calibrated θ is 3–7 mm; events then
        opened at every centimetre of a turn and lasted seconds, and fields fitted
        to such events came out metres wide and a tenth as strong (docs/agent.md).
    detector_min_duration_s, detector_merge_gap_s: breach detector settings.
    event_pre_onset_s, event_post_offset_s: frames kept around an event [s].
    candidate_stride: every k-th event frame contributes candidates.
    localisation_frames: at most this many event frames enter cause localisation.
    localisation_threshold, localisation_relative: the s_p threshold of Eq. 2 is
        max(localisation_threshold, localisation_relative × the best cell's s_p):
        an exact description ("industrial floor fan", best ≈ 1) keeps only cells
        that are mostly the object (silhouette cells mixed 50/50 with a rack
        still score 0.77), a loose one ("fan", best ≈ 0.53) still localises.
    fit_window_pre_s: (x, ν) samples from this long before onset up to the event's
        close are the field's training data [s].
    fit_target, peak_window_s: the field models ``"peak"`` — the largest ν within
        the next window (default; window = the planner's ``commit_s``): the error
        flying through a place leads to within one commitment, see
        :mod:`dfm2.agent.targets` — or raw ``"nu"``.
    min_event_peak_ratio: events peaking below this × θ are recorded but not sent to
        the reasoner (self-induced: braking, climbing).
    max_cause_distance_m: cause voxels farther than this from every position of the
        event are refused (a fan 10 m ahead did not push the robot here).
    max_cause_extent_m: cause voxels spanning more than this horizontally are refused.
    min_field_excess: a fitted field must predict, somewhere on the event's samples,
        at least this × θ above its floor (else the cause does not explain the breach
        and no entry is made).
    min_free_fit_samples: with fewer samples (or a class shape prior) the shape is
        fixed to the class prior or ``default_length_scales_m``.
    min_z_spread_m: samples spanning less height than this fit ℓxy only (ℓz at
        its default): one flight altitude cannot identify ℓz.
    min_reach_ratio: in that ℓxy-only fit, ℓxy ≥ this × the distance from the cause
        voxels to the nearest strong sample (see :mod:`dfm2.agent.learning`). One
        pass sees the field on one side only; a cross-aisle jet pushes as hard on
        the far side. Measured on the two-fan aisles (tests/agent/test_agent_sim.py,
        ``dfm2 demo``): with 1.0 and 1.25 the robot dodged to the far side of the
        second fan's jet and was blown into the rack; 1.5 and 2.0 passed both.
    min_fit_r2: a fitted shape explaining less of the variance falls back to the
        default shape.
    fit_positions: where each ν sample is placed for fitting and online learning —
        ``"plan"`` (x_plan(t), the paper's "errors along the planned path"; default)
        or ``"observed"`` (x_obs(t)). ν is the *accumulated* push, largest after the
        robot was blown downwind, so at x_obs the fan appears to push hardest far
        from itself (measured on the test aisle: R² 0.02 at x_obs vs 0.18 at x_plan).
    default_length_scales_m: (ℓxy, ℓz) [m] used when the shape is not fitted.
    field: kernel field settings.
    instance_spread: relative std of a class's intensity between instances: the
        field of a *re-identified* object adds (ρ·A)² to Var[A], so its μ + κσ allows
        it to be stronger than the one the entry was learned on (0: assume the same).
    complete_partial_views: a re-identified instance with fewer mapped voxels than
        the entry's cause is weighted up to the cause's voxel count (assumed at least
        as large as the object learned from until seen as fully).
    online_learning, online_radius_m, online_writeback_samples: feed (x, ν) samples
        taken within this distance of a re-identified instance to its field, and
        write them back to the library entry every N samples and at mission end.
    online_sample_spacing_m: an instance's online sample is skipped within this
        distance [m] of its previous one (nearby samples of a smooth field are not
        independent; counted as such they outweigh the event's data).
    buffer_max_frames: ring buffer length (frames).
    robot: embodiment named in narratives.
    stall_window_s, stall_progress_m, stall_relief: every ``stall_window_s`` in which
        the distance to the goal has not shrunk by ``stall_progress_m``, the hazard
        term's weight is multiplied by ``stall_relief``; every window with that much
        progress divides it back (up to 1); 0 s switches this off.
    cruise_speed_mps: the planner's top horizontal speed [m/s]: its primitives fly
        0, ⅓, ⅔ and 1 × this (the default library's 0, 0.5, 1.0, 1.5 m/s).
    goal_fade_radius_m: within this horizontal distance of the goal [m] the hazard
        term's weight fades linearly to 0 at the mission's goal tolerance (0 switches
        it off): the goal has to be reached whatever a field predicts there, so
        hovering beside it only adds time, not safety. A goal inside a predicted
        hazard stays reachable (all methods share it; keep-out spheres stay hard; no
        hazard → no effect).
    """

    method: str = "dfm2"
    hazard_term: str = "field"
    slow_loop: bool = True
    sphere_radius_m: float = 1.5
    sphere_cell_m: float = 0.4
    kappa: float = 1.0
    w_hazard: float = 10.0
    encoder: str = "sim-labels"
    encoder_options: dict[str, Any] = dc_field(default_factory=dict)
    reasoner: str = "offline"
    reasoner_options: dict[str, Any] = dc_field(default_factory=dict)
    reasoner_latency_s: float | None = None
    lister: str = "offline"
    lister_options: dict[str, Any] = dc_field(default_factory=dict)
    lister_latency_s: float | None = None
    min_model_latency_s: float = 1.0
    anticipative_period_s: float = 4.0
    gaussian_sigma_per_clearance: float = 0.5
    gaussian_weight: float = 1.0
    match_threshold: float = HotspotConfig().threshold
    voxel_size_m: float = 0.2
    max_range_m: float = 12.0
    occupancy_pixel_stride: int = 4
    semantic_pixel_stride: int = 2
    perception_every: int = 1
    instances_every: int = 3
    min_instance_voxels: int = 3
    track_radius_m: float = 1.5
    library_mode: str = "fresh"
    merge_similarity: float = 0.9
    calibration_warmup_s: float = 4.0
    fallback_threshold_m: float = 0.3
    min_threshold_m: float = 0.05
    detector_min_duration_s: float = 0.3
    detector_merge_gap_s: float = 0.5
    event_pre_onset_s: float = 2.0
    event_post_offset_s: float = 0.5
    candidate_stride: int = 2
    localisation_frames: int = 8
    localisation_threshold: float = 0.5
    localisation_relative: float = 0.8
    fit_window_pre_s: float = 2.0
    min_free_fit_samples: int = 12
    min_z_spread_m: float = 0.5
    min_reach_ratio: float = 2.0
    min_fit_r2: float = 0.05
    fit_positions: str = "plan"
    fit_target: str = "peak"
    peak_window_s: float = 1.0
    min_event_peak_ratio: float = 2.0
    max_cause_distance_m: float = 4.0
    max_cause_extent_m: float = 5.0
    min_field_excess: float = 1.0
    default_length_scales_m: tuple[float, float] = (0.8, 0.6)
    field: KernelFieldConfig = dc_field(default_factory=KernelFieldConfig)
    instance_spread: float = 0.5
    complete_partial_views: bool = True
    online_learning: bool = True
    online_radius_m: float = 3.0
    online_writeback_samples: int = 100
    online_sample_spacing_m: float = 0.25
    buffer_max_frames: int = 120
    robot: str = "quadrotor"
    stall_window_s: float = 5.0
    stall_progress_m: float = 0.5
    stall_relief: float = 0.5
    goal_fade_radius_m: float = 2.0
    cruise_speed_mps: float = 1.5

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or not self.method.strip():
            raise ValueError(f"method: must be a non-empty string, got {self.method!r}")
        hazard_term_class(self.hazard_term)
        if self.library_mode not in LIBRARY_MODES:
            raise ValueError(
                f"library_mode: must be one of {LIBRARY_MODES}, got {self.library_mode!r}"
            )
        if self.fit_positions not in FIT_POSITIONS:
            raise ValueError(
                f"fit_positions: must be one of {FIT_POSITIONS}, got {self.fit_positions!r}"
            )
        if self.fit_target not in FIT_TARGETS:
            raise ValueError(
                f"fit_target: unknown fit target {self.fit_target!r}; known: {sorted(FIT_TARGETS)}"
            )
        for name in _POSITIVE:
            _check_number(self, name, strictly=True)
        for name in _NON_NEGATIVE:
            _check_number(self, name, strictly=False)
        for name in _COUNTS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")
        for name in ("reasoner_latency_s", "lister_latency_s"):
            if getattr(self, name) is not None:
                _check_number(self, name, strictly=False)
        for name in (
            "match_threshold",
            "merge_similarity",
            "localisation_threshold",
            "localisation_relative",
        ):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and -1.0 <= v <= 1.0):
                raise ValueError(f"{name}: must be a cosine similarity in [-1, 1], got {v!r}")
        ls = tuple(self.default_length_scales_m)
        if len(ls) != 2 or not all(math.isfinite(v) and v > 0 for v in ls):
            raise ValueError(f"default_length_scales_m: need (ℓxy, ℓz) > 0, got {ls!r}")
        if not (math.isfinite(self.stall_relief) and 0.0 <= self.stall_relief <= 1.0):
            raise ValueError(f"stall_relief: must be in [0, 1], got {self.stall_relief!r}")
        if not isinstance(self.field, KernelFieldConfig):
            raise ValueError(f"field: expected a KernelFieldConfig, got {self.field!r}")
        for name in ("encoder_options", "reasoner_options", "lister_options"):
            if not isinstance(getattr(self, name), dict):
                raise ValueError(f"{name}: must be a dict")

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

    def with_overrides(self, **overrides: Any) -> AgentConfig:
        """A copy with some fields replaced; unknown names raise ``ValueError``."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"overrides: unknown AgentConfig field(s) {unknown}")
        return replace(self, **overrides)

    def to_dict(self) -> dict[str, Any]:
        """The resolved config as plain JSON-able values (tuples become lists)."""
        return _jsonable(asdict(self))


def _check_number(cfg: AgentConfig, name: str, *, strictly: bool) -> None:
    v = getattr(cfg, name)
    ok = not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)
    if not ok or v < 0 or (strictly and v == 0):
        raise ValueError(
            f"{name}: must be a finite number {'>' if strictly else '>='} 0, got {v!r}"
        )


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float | int | str | bool) or value is None:
        return value
    return repr(value)


def simulated_latency_s(measured_s: float, fixed_s: float | None, floor_s: float) -> float:
    """Sim time [s] until a reasoner / lister answer takes effect: ``fixed_s`` when
    set, else the measured wall time but at least ``floor_s``."""
    return float(fixed_s) if fixed_s is not None else max(float(measured_s), float(floor_s))
