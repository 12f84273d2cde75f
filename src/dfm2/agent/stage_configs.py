"""The agent's per-stage configs, composed into :class:`~dfm2.agent.config.AgentConfig`.

One frozen dataclass per stage, each validated on construction with errors that name
the dotted field (``"planner.cruise_speed_mps: must be a finite number > 0, got -1"``):
:class:`HazardTermConfig` (``hazard``), :class:`PlannerConfig` (``planner``),
:class:`PerceptionConfig` (``perception``), :class:`MonitorConfig` (``monitor``),
:class:`SlowLoopConfig` (``slow``), :class:`FitConfig` (``fit``) and
:class:`TransferConfig` (``transfer``). Units: metres, seconds, and the monitored
signal's unit (metres of tracking error for the quadrotor) for ν. docs/agent.md says
why each default is what it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

from dfm2._checks import check_count_fields, check_number_fields
from dfm2.agent.config_tree import check_types
from dfm2.agent.targets import FIT_TARGETS
from dfm2.disturbance import KernelFieldConfig
from dfm2.perception import HotspotConfig
from dfm2.planning import PrimitiveLibraryConfig, TrajectoryLibraryConfig

FIT_POSITIONS = ("plan", "observed")


# The dfm2._checks field checks with the stage's section in front of each name.
def _numbers(cfg: Any, names: tuple[str, ...], *, strictly: bool, **bounds: Any) -> None:
    check_number_fields(cfg, names, strict=strictly, prefix=f"{cfg._section}.", **bounds)


def _counts(cfg: Any, names: tuple[str, ...]) -> None:
    check_count_fields(cfg, names, prefix=f"{cfg._section}.")


def _cosines(cfg: Any, names: tuple[str, ...]) -> None:
    _numbers(cfg, names, strictly=False, low=-1, high=1, what="a cosine similarity")


def _typed(cfg: Any, kinds: dict[str, type]) -> None:
    check_types(cfg, kinds, prefix=f"{cfg._section}.")


@dataclass(frozen=True)
class HazardTermConfig:
    """Settings of the built-in hazard terms (:mod:`dfm2.agent.hazard_terms.builtin`).

    sphere_radius_m: fixed keep-out radius of ``"sphere"`` [m] (dfm2-avoid-R).
    sphere_cell_m: matched voxels are thinned to one sphere per cell of this edge [m]
        (the union of spheres changes by at most cell·√3/2).
    keep_out_passable: every keep-out (``"sphere"``, ``"anticipative-sphere"``) is
        shrunk to leave the robot's width (2 × (robot radius + safety margin)) free
        beside or over its object (:mod:`dfm2.agent.hazard_terms.passage`); False:
        the fixed radius, whatever it closes.
    keep_out_min_voxels: an instance with fewer matched voxels gets no keep-out (a
        few stray voxels on a rack face are a false match more often than a hazard).
    kappa: κ of ``"field"``'s μ + κσ.
    gaussian_sigma_per_clearance, gaussian_weight: ``"anticipative-gaussian"``'s
        Gaussians have σ = clearance × this and peak = weight × the lister's confidence.
    prior_sigma_per_clearance, prior_weight: ``"anticipative-field"``'s broad priors
        around listed hazards experience has not settled (σ = clearance × this, peak =
        weight × confidence); prior_supersede_m: a prior within this of a learned
        instance's voxels is dropped (the learned field takes over) [m];
        prior_clear_radius_m: a listed hazard the robot passed this close to
        (horizontally) with ν below θ throughout is cleared — harmless — and its
        description gets no prior again [m].
    """

    _section: ClassVar[str] = "hazard"
    sphere_radius_m: float = 1.5
    sphere_cell_m: float = 0.4
    keep_out_passable: bool = True
    keep_out_min_voxels: int = 1
    kappa: float = 1.0
    gaussian_sigma_per_clearance: float = 0.5
    gaussian_weight: float = 1.0
    prior_sigma_per_clearance: float = 0.75
    prior_weight: float = 0.5
    prior_supersede_m: float = 1.5
    prior_clear_radius_m: float = 2.0

    def __post_init__(self) -> None:
        names = (
            "sphere_radius_m",
            "sphere_cell_m",
            "gaussian_sigma_per_clearance",
            "prior_sigma_per_clearance",
            "prior_clear_radius_m",
        )
        _numbers(self, names, strictly=True)
        _numbers(
            self, ("kappa", "gaussian_weight", "prior_weight", "prior_supersede_m"), strictly=False
        )
        check_count_fields(self, ("keep_out_min_voxels",))


def _agent_trajectory() -> TrajectoryLibraryConfig:
    return TrajectoryLibraryConfig(w_hazard=10.0)


@dataclass(frozen=True)
class PlannerConfig:
    """The shared trajectory-library planner and the agent's weighting of its hazard term.

    cruise_speed_mps: top horizontal speed [m/s]: the primitives' speeds are scaled so
        their largest is this (the default library's 0, 0.5, 1.0, 1.5 m/s).
    stall_window_s, stall_progress_m, stall_relief: every ``stall_window_s`` in which
        the distance to the goal has not shrunk by ``stall_progress_m``, the hazard
        term's weight is multiplied by ``stall_relief``; every window with that much
        progress divides it back (up to 1); 0 s switches this off.
    goal_fade_radius_m: within this horizontal distance of the goal [m] the hazard
        term's weight fades linearly to 0 at the mission's goal tolerance (0 switches
        it off); keep-out spheres stay hard.
    trajectory: the planner's own settings (:class:`TrajectoryLibraryConfig`); its
        ``w_hazard`` is the hazard weight w shared by every method (10 here, against
        the planner's own default of 1), and its ``robot_radius_m`` is replaced by the
        mission's (``MissionSpec.robot_radius_m``).
    primitives: the motion-primitive library (:class:`PrimitiveLibraryConfig`), its
        speeds rescaled to ``cruise_speed_mps``.
    """

    _section: ClassVar[str] = "planner"
    cruise_speed_mps: float = 1.5
    stall_window_s: float = 5.0
    stall_progress_m: float = 0.5
    stall_relief: float = 0.5
    goal_fade_radius_m: float = 2.0
    trajectory: TrajectoryLibraryConfig = field(default_factory=_agent_trajectory)
    primitives: PrimitiveLibraryConfig = field(default_factory=PrimitiveLibraryConfig)

    def __post_init__(self) -> None:
        _numbers(self, ("cruise_speed_mps", "stall_progress_m"), strictly=True)
        _numbers(self, ("stall_window_s", "goal_fade_radius_m"), strictly=False)
        _numbers(self, ("stall_relief",), strictly=False, high=1)
        _typed(self, {"trajectory": TrajectoryLibraryConfig, "primitives": PrimitiveLibraryConfig})
        if not max(self.primitives.speeds_mps) > 0:
            raise ValueError(
                "planner.primitives.speeds_mps: needs a speed > 0 to scale to cruise_speed_mps"
            )

    def library_configs(
        self, robot_radius_m: float
    ) -> tuple[PrimitiveLibraryConfig, TrajectoryLibraryConfig]:
        """(primitives at the cruise speed, planner settings for this robot radius)."""
        base = self.primitives
        scale = self.cruise_speed_mps / max(base.speeds_mps)
        primitives = replace(base, speeds_mps=tuple(v * scale for v in base.speeds_mps))
        return primitives, replace(self.trajectory, robot_radius_m=robot_radius_m)


@dataclass(frozen=True)
class PerceptionConfig:
    """Dense features → semantic hazard map and occupancy (the fast loop's perception).

    match_threshold: cosine similarity at which a feature cell matches a library
        entry (hotspots, map instances).
    voxel_size_m: semantic and occupancy voxel edge [m]; max_range_m: depth used [m].
    occupancy_pixel_stride, semantic_pixel_stride: back-projection strides [px].
    perception_every: encode every k-th camera frame; instances_every: re-extract
        hazard instances every k-th encoded frame.
    min_instance_voxels: smallest instance; track_radius_m: an instance within this
        distance of last refresh's instance of the same entry is the same object.
    vocabulary: object names a real encoder's features are labelled with to find the
        objects in view (:class:`~dfm2.perception.VocabularyDetector`) for the
        reasoner's candidates and the lister; unused when the encoder detects objects
        itself (the simulator's perception model).
    """

    _section: ClassVar[str] = "perception"
    match_threshold: float = HotspotConfig().threshold
    voxel_size_m: float = 0.2
    max_range_m: float = 12.0
    occupancy_pixel_stride: int = 4
    semantic_pixel_stride: int = 2
    perception_every: int = 1
    instances_every: int = 3
    min_instance_voxels: int = 3
    track_radius_m: float = 1.5
    vocabulary: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _numbers(self, ("voxel_size_m", "max_range_m", "track_radius_m"), strictly=True)
        if isinstance(self.vocabulary, str) or not all(
            isinstance(v, str) and v for v in self.vocabulary
        ):
            raise ValueError(
                f"perception.vocabulary: expected a list of object names, got {self.vocabulary!r}"
            )
        object.__setattr__(self, "vocabulary", tuple(self.vocabulary))
        counts = ("occupancy_pixel_stride", "semantic_pixel_stride", "perception_every")
        _counts(self, (*counts, "instances_every", "min_instance_voxels"))
        _cosines(self, ("match_threshold",))


@dataclass(frozen=True)
class MonitorConfig:
    """Calibration, breach detector and ring buffer (:mod:`dfm2.monitor`).

    calibration_warmup_s: ν is ignored this long after the start of the calibration
        flight and of the mission (the drone lags its plan while accelerating).
    fallback_threshold_m: θ when calibration is impossible (too few samples).
    min_threshold_m: θ is at least this (``CalibrationConfig.min_threshold``): 5 cm,
        the still-air tracking accuracy of a small quadrotor on a visual-inertial pose
        estimate (the simulator has none, and its calibrated θ was millimetres).
    detector_min_duration_s, detector_merge_gap_s: breach detector settings.
    buffer_max_frames: ring buffer length (frames).
    """

    _section: ClassVar[str] = "monitor"
    calibration_warmup_s: float = 4.0
    fallback_threshold_m: float = 0.3
    min_threshold_m: float = 0.05
    detector_min_duration_s: float = 0.3
    detector_merge_gap_s: float = 0.5
    buffer_max_frames: int = 120

    def __post_init__(self) -> None:
        _numbers(self, ("fallback_threshold_m",), strictly=True)
        names = ("calibration_warmup_s", "min_threshold_m", "detector_min_duration_s")
        _numbers(self, (*names, "detector_merge_gap_s"), strictly=False)
        _counts(self, ("buffer_max_frames",))


@dataclass(frozen=True)
class SlowLoopConfig:
    """From a closed event to a localised cause (:mod:`dfm2.agent.slow_loop`).

    event_pre_onset_s, event_post_offset_s: frames kept around an event [s].
    candidate_stride: every k-th event frame contributes candidates.
    localisation_frames: at most this many event frames enter cause localisation.
    localisation_threshold, localisation_relative: the s_p threshold of Eq. 2 is
        max(localisation_threshold, localisation_relative × the best cell's s_p).
    localisation_min_cluster_share: a voxel cluster with less than this share of the
        largest cluster's pixels is not a cause (:class:`LocalisationConfig`).
    min_event_peak_ratio: events peaking below this × θ are recorded but not sent to
        the reasoner (self-induced: braking, climbing).
    max_cause_distance_m: cause voxels farther than this from every position of the
        event are refused; max_cause_extent_m: cause voxels spanning more than this
        horizontally are refused (structure, not a hazard).
    """

    _section: ClassVar[str] = "slow"
    event_pre_onset_s: float = 2.0
    event_post_offset_s: float = 0.5
    candidate_stride: int = 2
    localisation_frames: int = 8
    localisation_threshold: float = 0.5
    localisation_relative: float = 0.8
    localisation_min_cluster_share: float = 0.1  # tuned on the attribution tune split
    min_event_peak_ratio: float = 2.0
    max_cause_distance_m: float = 4.0
    max_cause_extent_m: float = 5.0

    def __post_init__(self) -> None:
        names = ("min_event_peak_ratio", "max_cause_distance_m", "max_cause_extent_m")
        _numbers(self, names, strictly=True)
        _numbers(self, ("event_pre_onset_s", "event_post_offset_s"), strictly=False)
        _counts(self, ("candidate_stride", "localisation_frames"))
        _cosines(self, ("localisation_threshold", "localisation_relative"))
        share = self.localisation_min_cluster_share
        if not (isinstance(share, int | float) and 0.0 <= share <= 1.0):
            raise ValueError(f"localisation_min_cluster_share: must be in [0, 1], got {share!r}")


@dataclass(frozen=True)
class FitConfig:
    """Characterising a localised cause (:mod:`dfm2.agent.learning`).

    field: kernel field settings (:class:`~dfm2.disturbance.KernelFieldConfig`).
    fit_positions: where each ν sample is placed for fitting and online learning —
        ``"plan"`` (x_plan(t), the paper's "errors along the planned path") or
        ``"observed"`` (x_obs(t)).
    fit_target: a registered target (:data:`dfm2.agent.targets.FIT_TARGETS`):
        ``"peak"`` (the largest ν within the next ``peak_window_s``) or raw ``"nu"``.
    fit_window_pre_s: (x, ν) samples from this long before onset up to the event's
        close are the field's training data [s].
    min_free_fit_samples: with fewer samples (or a class shape prior) the shape is
        fixed to the class prior or ``default_length_scales_m``.
    min_z_spread_m: samples spanning less height than this fit ℓxy only.
    min_reach_ratio: in that ℓxy-only fit, ℓxy ≥ this × the distance from the cause
        voxels to the nearest strong sample.
    min_fit_r2: a fitted shape explaining less of the variance falls back to the
        default shape.
    min_field_excess: a fitted field must predict, somewhere on the event's samples,
        at least this × θ above its floor (else no entry is made).
    default_length_scales_m: (ℓxy, ℓz) [m] used when the shape is not fitted.
    merge_similarity: a cause this similar to an entry with a field refines it, and
        its library entry merges into it.
    """

    _section: ClassVar[str] = "fit"
    field: KernelFieldConfig = field(default_factory=KernelFieldConfig)
    fit_positions: str = "plan"
    fit_target: str = "peak"
    peak_window_s: float = 1.0
    fit_window_pre_s: float = 2.0
    min_free_fit_samples: int = 12
    min_z_spread_m: float = 0.5
    min_reach_ratio: float = 2.0
    min_fit_r2: float = 0.05
    min_field_excess: float = 1.0
    default_length_scales_m: tuple[float, float] = (0.8, 0.6)
    merge_similarity: float = 0.9

    def __post_init__(self) -> None:
        _typed(self, {"field": KernelFieldConfig})
        if self.fit_positions not in FIT_POSITIONS:
            raise ValueError(
                f"fit.fit_positions: must be one of {FIT_POSITIONS}, got {self.fit_positions!r}"
            )
        FIT_TARGETS.lookup(self.fit_target, "fit.fit_target")
        _numbers(self, ("peak_window_s",), strictly=True)
        names = ("fit_window_pre_s", "min_z_spread_m", "min_reach_ratio", "min_fit_r2")
        _numbers(self, (*names, "min_field_excess"), strictly=False)
        _counts(self, ("min_free_fit_samples",))
        _cosines(self, ("merge_similarity",))
        ls = tuple(self.default_length_scales_m)
        if len(ls) != 2 or not all(math.isfinite(v) and v > 0 for v in ls):
            raise ValueError(f"fit.default_length_scales_m: need (ℓxy, ℓz) > 0, got {ls!r}")


@dataclass(frozen=True)
class TransferConfig:
    """A learned field on each tracked instance (:mod:`dfm2.agent.instance_fields`).

    instance_spread: relative std of a class's intensity between instances: the field
        of a *re-identified* object adds (ρ·A)² to Var[A] (0: assume the same).
    complete_partial_views: a re-identified instance with fewer mapped voxels than the
        entry's cause is weighted up to the cause's voxel count, if it has at least
        ``complete_min_voxels`` voxels, by at most ``max_voxel_weight`` (>= 1;
        ``inf``: up to the whole cause, uncapped).
    online_learning, online_radius_m, online_writeback_samples: feed (x, ν) samples
        taken within this distance of a re-identified instance to its field, and write
        them back to the library entry every N samples and at mission end.
    online_sample_spacing_m: an instance's online sample is skipped within this
        distance [m] of its previous one.
    """

    _section: ClassVar[str] = "transfer"
    instance_spread: float = 0.5
    complete_partial_views: bool = True
    complete_min_voxels: int = 8
    max_voxel_weight: float = 5.0
    online_learning: bool = True
    online_radius_m: float = 3.0
    online_writeback_samples: int = 100
    online_sample_spacing_m: float = 0.25

    def __post_init__(self) -> None:
        _numbers(self, ("online_radius_m",), strictly=True)
        _numbers(self, ("instance_spread", "online_sample_spacing_m"), strictly=False)
        _counts(self, ("complete_min_voxels", "online_writeback_samples"))
        w = self.max_voxel_weight
        if isinstance(w, bool) or not isinstance(w, int | float) or not w >= 1.0:
            raise ValueError(f"transfer.max_voxel_weight: must be >= 1, got {w!r}")
