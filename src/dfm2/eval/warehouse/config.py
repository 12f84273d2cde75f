"""Settings and per-trial records of the warehouse benchmark
(:mod:`dfm2.eval.warehouse.bench`): the methods it runs by default, its
:class:`BenchConfig` and :class:`TrialResult`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dfm2.eval.common.suite import SuiteSettings

DEFAULT_METHODS = (
    "droan-gl",
    "pro-active",
    "pro-active-avoid",
    "dfm2-avoid-1.5",
    "dfm2-avoid-2.5",
    "dfm2",
    "dfm2-anticipative",
)


@dataclass(frozen=True)
class BenchConfig(SuiteSettings):
    """The warehouse suite's settings (the shared ones: :class:`SuiteSettings`).

    trials: random warehouses; methods: registered agent names (default the six of
    Table I and ``dfm2-anticipative``); scenario_file: fly this scenario instead of
    generated warehouses; calibration_s: calibration flight length; library_mode:
    ``"carry"`` is the experience the danger library is for (docs/bench.md);
    cruise_speed_mps: every method's (and the calibration flight's) planner top speed
    (None: the agents' default 1.5 m/s; docs/bench.md has the paper's ≈ 1 m/s);
    agents: ``AgentConfig.to_dict()`` by method; record_dir: write every trial's
    mission as a ROS 2 bag under this folder, ``<method>/trial-<k>`` (docs/rosbag.md;
    None: no recording); rerun_dir: the same as rerun recordings,
    ``<method>/trial-<k>.rrd`` (docs/rerun.md); world: overrides of
    :class:`~dfm2.sim.drone.warehouse.WarehouseConfig` fields
    (``{"hazards_per_aisle": (1, 1)}``).
    """

    trials: int = 25
    methods: tuple[str, ...] = DEFAULT_METHODS
    resolution: tuple[int, int] = (240, 180)
    cruise_speed_mps: float | None = None
    record_dir: str | None = None
    rerun_dir: str | None = None

    @staticmethod
    def world_type() -> type:
        """:class:`~dfm2.sim.drone.warehouse.WarehouseConfig`."""
        from dfm2.sim.drone.warehouse import WarehouseConfig

        return WarehouseConfig

    def __post_init__(self) -> None:
        super().__post_init__()
        for flag, folder in (("--record", self.record_dir), ("--rerun", self.rerun_dir)):
            if folder is not None and Path(folder).exists():
                raise ValueError(f"{flag}: {folder} exists; recordings are never overwritten")
        v = self.cruise_speed_mps
        if v is not None and not (isinstance(v, int | float) and 0.0 < v <= 5.0):
            raise ValueError(f"cruise_speed_mps: must be in (0, 5] m/s or None, got {v!r}")

    @property
    def agent_overrides(self) -> dict[str, Any]:
        """AgentConfig fields every agent of the run gets (the calibration's too)."""
        if self.cruise_speed_mps is None:
            return {}
        return {"cruise_speed_mps": float(self.cruise_speed_mps)}


@dataclass(frozen=True)
class TrialResult:
    """One method on one trial; worker_lost: set when the worker running it was lost
    and its work unit ran again (:mod:`dfm2.eval.common.ray_executor`)."""

    method: str
    trial: int
    seed: int
    outcome: str
    arrival_time_s: float
    path_length_m: float
    cum_disturbance_m: float
    norm_cum_disturbance_cm: float
    crash_label: str | None
    wall_time_s: float
    events: int = 0
    library_entries: int = 0
    library: list[str] = field(default_factory=list)
    trajectory_xy: list[list[float]] = field(default_factory=list)
    error: str | None = None
    cum_tracking_error_m: float = float("nan")
    theta_m: float = float("nan")
    crash_site: str | None = None
    worker_lost: str | None = None

    @property
    def success(self) -> bool:
        """Reached the goal."""
        return self.outcome == "goal"
