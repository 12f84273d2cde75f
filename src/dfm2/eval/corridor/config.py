"""Settings and per-trial records of the corridor benchmark (:mod:`dfm2.eval.corridor.bench`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from dfm2.eval.common.perception import with_perception
from dfm2.eval.common.suite import SuiteSettings, at_resolution, world_config

CORRIDOR_METHODS = ("dwa", "dwa+dfm2")
METRIC_KEYS = ("inlier_ratio", "cov_trace", "degradation_time_s")


@dataclass(frozen=True)
class CorridorBenchConfig(SuiteSettings):
    """The corridor suite's settings (the shared ones: :class:`SuiteSettings`).

    trials: corridors; methods: ground-agent names (default ``dwa``, ``dwa+dfm2``);
    scenario_file: drive this corridor file in every trial; library_mode:
    :mod:`dfm2.eval.corridor.bench`; agents: ``GroundAgentConfig.to_dict()`` by
    method; world: overrides of
    :class:`~dfm2.sim.ground.corridor_gen.CorridorGenConfig` fields
    (``{"n_legs": (2, 2)}``)."""

    trials: int = 40
    methods: tuple[str, ...] = CORRIDOR_METHODS
    resolution: tuple[int, int] = (160, 120)

    @staticmethod
    def world_type() -> type:
        """:class:`~dfm2.sim.ground.corridor_gen.CorridorGenConfig`."""
        from dfm2.sim.ground.corridor_gen import CorridorGenConfig

        return CorridorGenConfig

    def __post_init__(self) -> None:
        from dfm2.agent.ground.agent import GROUND_METHODS

        super().__post_init__()
        unknown = [m for m in self.methods if m not in GROUND_METHODS and m not in self.agents]
        if unknown:
            raise ValueError(f"methods: unknown {unknown}; known: {sorted(GROUND_METHODS)}")


@dataclass(frozen=True)
class CorridorTrialResult:
    """One method on one trial (metrics of the mission, see the module docstring);
    worker_lost: set when the worker running it was lost and its work unit ran again."""

    method: str
    trial: int
    seed: int
    outcome: str
    duration_s: float
    path_length_m: float
    inlier_ratio: float
    cov_trace: float
    degradation_time_s: float
    theta: float
    max_pose_error_m: float
    wall_time_s: float
    events: int = 0
    library: list[str] = field(default_factory=list)
    trajectory_xy: list[list[float]] = field(default_factory=list)
    cov_trace_trace: list[float] = field(default_factory=list)
    error: str | None = None
    worker_lost: str | None = None

    @property
    def success(self) -> bool:
        """Reached the goal (and truly there)."""
        return self.outcome == "goal"


def ground_agent_config(config: CorridorBenchConfig, method: str) -> Any:
    """The resolved :class:`~dfm2.agent.ground.GroundAgentConfig` ``method`` drives in
    this run: its saved config (``config.agents``) or the registry's, its library
    carried over trials with ``library_mode="carry"``, at the run's perception preset."""
    from dataclasses import replace

    from dfm2.agent.ground.agent import GROUND_METHODS, GroundAgentConfig

    saved = config.agents.get(method)
    cfg = GroundAgentConfig.from_dict(saved) if saved is not None else GROUND_METHODS[method]()
    if config.library_mode == "carry":
        cfg = replace(cfg, stages=cfg.stages.with_overrides(library_mode="carry"))
    return with_perception(cfg, config.perception, method)


def trial_scenario(config: CorridorBenchConfig, trial: int) -> tuple[Any, int]:
    """(scenario, seed) of one trial, camera at the configured resolution."""
    from dfm2.sim.ground.corridor_gen import generate_corridor
    from dfm2.sim.ground.corridor_io import load_corridor

    seed = config.first_seed + trial
    if config.scenario_file:
        sc = load_corridor(config.scenario_file)
    else:
        sc = generate_corridor(seed, world_config(config.world_type(), config))
    return at_resolution(sc, config.resolution, config.camera_backend), seed
