"""The wheeled robot's agent (paper §VII): the same DFM2 stages, another body and signal.

:class:`GroundAgent` is an :class:`~dfm2.agent.dfm2_agent.ExperienceAgent` — the same
calibration, fast loop (encoder, hotspots against the danger library, semantic
voxels, hazard instances with transferred fields), slow loop (breach detector,
narration, cause reasoner, Eq. 2 localisation, :class:`VoxelKernelField` fit, danger
library) — with its two embodiment hooks replaced:

* **signal** — ν = Tr(Σ_pose) of the pose covariance the robot's estimator reports
  (``RobotState.pose_covariance``; :class:`~dfm2.monitor.CovarianceTraceSignal`),
  placed at the *estimated* position lifted to the camera height
  (``DWAConfig.hazard_height_m``): where the robot was when its odometry degraded.
  The slow loop narrates and files its entries as ``"cov_trace"``.
* **control** — :class:`~dfm2.planning.DWAPlanner` on the estimated pose, obstacles
  from the laser scan (:func:`~dfm2.planning.scan_to_points`), and the method's
  hazard term (the learned covariance-inflation fields, w·(μ + κσ) above their
  floors) used as an artificial potential field twice: as the DWA's hazard cost
  along each rollout (weight ``hazard_weight`` / θ — the fields predict ν, so
  dividing by the calibrated threshold makes the weight unit-free), and as the
  repulsion that moves the corners of the reference the DWA follows
  (:mod:`dfm2.agent.ground.path`). The term is sampled on a grid around the robot
  (:class:`~dfm2.planning.grid_cost.GridHazardCost`); semantic frames enter the
  hazard map only while ν ≤ ``map_gate`` · θ (a drifting estimate smears the map).

Methods (:data:`GROUND_METHODS`): ``dwa`` (geometry only, no slow loop) and
``dwa+dfm2`` (learned fields). :func:`make_ground_agent` builds one by name.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import check_positive
from dfm2.agent.base import MissionSpec
from dfm2.agent.config import FORMER_NAMES, AgentConfig
from dfm2.agent.config_tree import apply_overrides, check_types, config_from_dict, config_to_dict
from dfm2.agent.dfm2_agent import ExperienceAgent
from dfm2.agent.ground.path import ApfConfig, densify, repel_corners
from dfm2.agent.registry import Registry
from dfm2.disturbance import KernelFieldConfig
from dfm2.monitor import make_signal
from dfm2.planning import DWAConfig, DWAPlanner, HazardCost, scan_to_points
from dfm2.planning.grid_cost import GridHazardCost
from dfm2.types import Observation, VelocityCommand

SIGNAL_KIND = "cov_trace"


def ground_stage_config(
    method: str, hazard_term: str, slow_loop: bool, **extra: Any
) -> AgentConfig:
    """The DFM2 stage settings for the wheeled robot (units of ν: Tr(Σ) [m² + rad²]),
    by section; ``extra`` (leaf names or dotted paths) is applied on top."""
    base: dict[str, Any] = {
        "robot": "wheeled robot",
        # a cell half sheet, half wall still scores ≈ 0.7 against a sheet entry and its
        # nearest surface is often the wall beside the sheet (grazing views along a
        # corridor): 0.75 keeps cells that are mostly sheet (black ↔ white: 0.84)
        "perception": {"max_range_m": 8.0, "voxel_size_m": 0.25, "match_threshold": 0.75},
        # ν is a covariance trace here, and the VO model is noisy: no floor on θ
        "monitor": {
            "calibration_warmup_s": 2.0,
            "fallback_threshold_m": 0.01,
            "min_threshold_m": 0.0,
        },
        "slow": {
            "event_pre_onset_s": 3.0,
            "max_cause_distance_m": 5.0,
            "max_cause_extent_m": 5.0,
            "min_event_peak_ratio": 2.0,
        },
        # fit_positions "plan": the lifted estimated position (see module docstring). One
        # pass along a 2.5 m corridor does not identify ℓxy (R² flat for ℓxy ≥ 1.5 m,
        # docs/corridor.md): fits are capped at 2.5 m and fall back to (2, 1) m
        "fit": {
            "fit_positions": "plan",
            "fit_target": "peak",
            "peak_window_s": 1.5,
            "fit_window_pre_s": 3.0,
            "field": KernelFieldConfig(length_scale_bounds_m=(0.2, 2.5)),
            "default_length_scales_m": (2.0, 1.0),
            "min_field_excess": 0.5,
        },
        "transfer": {"online_radius_m": 3.0},
    }
    stages = AgentConfig(method=method, hazard_term=hazard_term, slow_loop=slow_loop)
    return stages.with_overrides(base).with_overrides(extra)


@dataclass(frozen=True)
class GroundAgentConfig:
    """stages: the DFM2 stages (an :class:`AgentConfig`); dwa: the local planner;
    hazard_weight: the DWA's hazard weight in units of 1/θ (module docstring);
    hazard_grid_half_m, hazard_grid_cell_m, hazard_refresh_s: the hazard term is
    sampled on a grid of this half-size and cell [m] around the robot
    (:class:`~dfm2.planning.grid_cost.GridHazardCost`), rebuilt when the term changes,
    the robot nears the grid's edge, or every ``hazard_refresh_s`` [s] (online
    learning refines the fields); map_gate: semantic frames enter the hazard map only
    while ν ≤ map_gate · θ — a drifting estimate would smear what it maps (a robot
    does not map while it knows it is lost); apf: the potential-field repulsion of
    the reference's corners (:mod:`dfm2.agent.ground.path`); hazard_cap: the
    gridded term is clipped at this × θ (one very strong field must not freeze the
    DWA)."""

    stages: AgentConfig = field(
        default_factory=lambda: ground_stage_config("dwa+dfm2", "field", True)
    )
    dwa: DWAConfig = field(
        default_factory=lambda: DWAConfig(
            max_yaw_rate_rps=1.2, max_accel_mps2=0.8, max_yaw_accel_rps2=2.5
        )
    )
    hazard_weight: float = 0.3
    hazard_grid_half_m: float = 3.5
    hazard_grid_cell_m: float = 0.2
    hazard_refresh_s: float = 2.0
    map_gate: float = 1.5
    hazard_cap: float = 3.0
    apf: ApfConfig = field(default_factory=ApfConfig)

    def __post_init__(self) -> None:
        check_types(self, {"stages": AgentConfig, "dwa": DWAConfig})
        check_positive(self.hazard_weight, "hazard_weight", allow_zero=True)
        check_types(self, {"apf": ApfConfig})
        names = ("hazard_grid_half_m", "hazard_grid_cell_m", "hazard_refresh_s", "map_gate")
        for name in (*names, "hazard_cap"):
            check_positive(getattr(self, name), name)

    def to_dict(self) -> dict[str, Any]:
        """The resolved config as nested plain JSON-able values."""
        return config_to_dict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> GroundAgentConfig:
        """The config :meth:`to_dict` wrote (unknown keys refused by dotted name)."""
        return config_from_dict(cls, data)

    def with_overrides(
        self, overrides: Mapping[str, Any] | None = None, **leaf_overrides: Any
    ) -> GroundAgentConfig:
        """A copy with fields replaced, by dotted path (``"dwa.max_speed_mps"``,
        ``"stages.planner.cruise_speed_mps"``) or by a leaf name unique in the tree."""
        merged = {**dict(overrides or {}), **leaf_overrides}
        aliases = {k: f"stages.{v}" for k, v in FORMER_NAMES.items()}
        return apply_overrides(self, merged, aliases)


class GroundAgent(ExperienceAgent):
    """DWA + (optionally) DFM2 on the wheeled robot (see module docstring)."""

    def __init__(self, config: GroundAgentConfig | None = None, **components: Any) -> None:
        self.ground = config or GroundAgentConfig()
        if not isinstance(self.ground, GroundAgentConfig):
            raise ValueError(f"config: expected a GroundAgentConfig, got {type(config).__name__}")
        super().__init__(self.ground.stages, **components)
        if self.slow is not None:
            self.slow.signal_kind = SIGNAL_KIND
        self.signal = make_signal(SIGNAL_KIND)
        self.dwa = DWAPlanner(self.ground.dwa)
        self._nu: float | None = None
        self.last_plan = None
        self._grid: GridHazardCost | None = None
        self._grid_key: tuple[int, ...] = ()

    def reset(self, mission: MissionSpec) -> None:
        super().reset(mission)
        ref = np.asarray(mission.reference_waypoints_m, dtype=float)
        self._reference_xy = ref[:, :2].copy()
        self._goal_xy = np.asarray(mission.goal_m, dtype=float)[:2].copy()
        self.dwa = DWAPlanner(self.ground.dwa)
        self._nu, self.last_plan, self._grid, self._grid_t = None, None, None, 0.0
        self._grid_key: tuple[int, ...] = ()
        self._dense_reference = densify(self._reference_xy, self.ground.apf.spacing_m)
        self._apf_reference = self._dense_reference
        self._theta_inv = 1.0
        self._map_allowed: bool | None = None

    def start_mission(self, observation: Observation) -> None:
        super().start_mission(observation)
        theta = self.calibration.threshold if self.calibration is not None else None
        theta = theta or self.config.monitor.fallback_threshold_m
        self._theta_inv = 1.0 / max(float(theta), 1e-12)
        w = self.ground.hazard_weight * self._theta_inv
        self.dwa = DWAPlanner(replace(self.ground.dwa, w_hazard=w))

    def act(self, observation: Observation) -> VelocityCommand:
        if self._in_mission:
            if self._map_allowed is None:
                self._map_allowed = self.fast.perceive_on
            cov = observation.state.pose_covariance
            nu = None if cov is None else float(np.trace(np.asarray(cov, dtype=float)))
            gate = self.ground.map_gate / self._theta_inv
            self.fast.perceive_on = self._map_allowed and (nu is None or nu <= gate)
        return super().act(observation)

    @property
    def tracking_error_m(self) -> float | None:
        """None: this robot monitors its pose covariance, not a tracking error."""
        return None

    @property
    def cov_trace(self) -> float | None:
        """ν = Tr(Σ_pose) at the last :meth:`act` (None before the first)."""
        return self._nu

    # ------------------------------------------------------------------ hooks
    def _signal(self, obs: Observation) -> tuple[float | None, NDArray[np.float64]]:
        st = obs.state
        x = np.array([st.position_m[0], st.position_m[1], self.ground.dwa.hazard_height_m])
        if st.pose_covariance is None:
            self._nu = None
            return None, x
        self._nu = float(self.signal.evaluate(cov_pose=st.pose_covariance)[0])
        return self._nu, x

    def _control(self, obs: Observation, hazard: HazardCost | None) -> VelocityCommand:
        st = obs.state
        yaw = st.yaw_rad
        pose = np.array([st.position_m[0], st.position_m[1], yaw])
        v = float(st.velocity_mps[0] * np.cos(yaw) + st.velocity_mps[1] * np.sin(yaw))
        w = float(st.angular_velocity_radps[2])
        if obs.scan is not None:
            s = obs.scan
            points = scan_to_points(s.ranges_m, s.angles_rad, pose, s.max_range_m)
        else:
            points = np.zeros((0, 2))
        grid = self._gridded(hazard, pose[:2], float(obs.t_s), points)
        plan = self.dwa.plan(
            pose,
            [v, w],
            self._goal_xy,
            points,
            hazard_cost=grid,
            reference_xy=self._reference_xy if grid is None else self._apf_reference,
        )
        self.last_plan = plan
        vc, wc = (float(c) for c in plan.command_vw)
        return VelocityCommand(vc * np.cos(yaw), vc * np.sin(yaw), 0.0, wc)

    def _gridded(
        self,
        hazard: HazardCost | None,
        xy: NDArray[np.float64],
        t_s: float,
        obstacles_xy: NDArray[np.float64],
    ) -> GridHazardCost | None:
        """The hazard term on a grid around the robot (rebuilt as the config says),
        and the reference reshaped by it."""
        g = self.ground
        if hazard is None:
            self._grid = None
            return None
        grid = self._grid
        theta_now = 1.0 / self._theta_inv
        # the fast loop rebuilds its term whenever instances are re-extracted; only a
        # change of the fields themselves (a new entry, a grown instance) matters
        key = tuple(id(f) for f in getattr(hazard, "fields", [hazard]))
        stale = (
            grid is None
            or key != self._grid_key
            or not grid.covers(xy, g.hazard_grid_half_m - 1.5)
            or t_s - self._grid_t >= g.hazard_refresh_s
        )
        if stale:
            grid = GridHazardCost(
                hazard,
                xy,
                g.dwa.hazard_height_m,
                g.hazard_grid_half_m,
                g.hazard_grid_cell_m,
                cap=g.hazard_cap * theta_now,
            )
            self._grid, self._grid_t, self._grid_key = grid, t_s, key
            theta = 1.0 / self._theta_inv
            corners = repel_corners(self._reference_xy, grid, theta, obstacles_xy, g.apf)
            self._apf_reference = densify(corners, g.apf.spacing_m)
        return grid

    def summary(self) -> dict[str, Any]:
        out = super().summary()
        out["config"] = self.ground.to_dict()
        out["signal"] = SIGNAL_KIND
        return out


GroundConfigFactory = Callable[[], GroundAgentConfig]

GROUND_METHODS: Registry[GroundConfigFactory] = Registry(
    "method",
    {
        "dwa": lambda: GroundAgentConfig(stages=ground_stage_config("dwa", "none", False)),
        "dwa+dfm2": lambda: GroundAgentConfig(
            stages=ground_stage_config("dwa+dfm2", "field", True)
        ),
    },
    arg="config_factory",
)


def make_ground_agent(
    name: str,
    *,
    components: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
    **stage_overrides: Any,
) -> GroundAgent:
    """A :class:`GroundAgent` for method ``name`` (``dwa`` or ``dwa+dfm2``) with
    ``overrides`` of the :class:`GroundAgentConfig` (dotted paths or unique leaf
    names) and the stages' :class:`AgentConfig` fields replaced by ``stage_overrides``
    (``library_mode="carry"``)."""
    cfg = GROUND_METHODS.lookup(name)()
    if overrides:
        cfg = cfg.with_overrides(overrides)
    if stage_overrides:
        cfg = replace(cfg, stages=cfg.stages.with_overrides(**stage_overrides))
    return GroundAgent(cfg, **dict(components or {}))
