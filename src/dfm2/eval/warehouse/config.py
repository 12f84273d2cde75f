"""Settings and per-trial records of the warehouse benchmark
(:mod:`dfm2.eval.warehouse.bench`): the methods it runs by default, its
:class:`BenchConfig` and :class:`TrialResult`."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dfm2._checks import check_number_fields
from dfm2.eval.common.perception import check_perception
from dfm2.eval.common.suite import check_suite_config, world_config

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
class BenchConfig:
    """trials: random warehouses; methods: registered agent names; split: the worlds'
    split, ``"test"`` (reported results) or ``"tune"`` (development; docs/bench.md
    "Protocol"); first_seed: seed of trial 0 (None: the split's first, 1 or 100 001;
    every trial's seed must lie in the split); workers: processes; resolution:
    camera (width, height) [px]; camera_backend: draw every trial's frames with this
    ``CameraSpec.backend`` (None: the scenarios' own, ``raycast`` by default);
    scenario_file: fly this scenario instead of generated warehouses (its seed
    varies per trial); calibration_s: calibration flight length; library_mode:
    "carry" (default: a learning method's library carries over its trials in
    order, within one worker — the experience the danger library is for) or
    "fresh" (every trial starts with an empty library; docs/bench.md);
    cruise_speed_mps: every method's (and the calibration flight's) planner top speed
    (None: the agents' default 1.5 m/s; docs/bench.md has the paper's ≈ 1 m/s);
    perception: every agent's simulated perception preset (``oracle``, ``realistic``,
    ``harsh``; None: each agent's own encoder settings, ``realistic`` by default);
    agents: saved agent configs by method (``AgentConfig.to_dict()``, from a run's
    config.json): a method listed here is built from it, not from the registry;
    record_dir: write every trial's mission as a ROS 2 bag under this folder,
    ``<method>/trial-<k>`` (docs/rosbag.md; None: no recording); rerun_dir: the same
    as rerun recordings, ``<method>/trial-<k>.rrd`` (docs/rerun.md); executor: what
    runs the trials, ``"process"`` (this machine's worker processes) or ``"ray"`` (Ray
    tasks; :mod:`dfm2.eval.common.executors`); address: the Ray cluster to run on
    (None: a local Ray runtime; only with ``executor="ray"``); world: overrides of the
    warehouse generator's :class:`~dfm2.sim.drone.warehouse.WarehouseConfig` fields
    (``{"hazards_per_aisle": (1, 1)}``; not with a scenario file).
    """

    trials: int = 25
    methods: tuple[str, ...] = DEFAULT_METHODS
    first_seed: int | None = None
    workers: int = max(1, os.cpu_count() or 1)
    resolution: tuple[int, int] = (240, 180)
    camera_backend: str | None = None
    scenario_file: str | None = None
    calibration_s: float = 10.0
    library_mode: str = "carry"
    cruise_speed_mps: float | None = None
    perception: str | None = None
    agents: dict[str, Any] = field(default_factory=dict)
    record_dir: str | None = None
    rerun_dir: str | None = None
    split: str = "test"
    executor: str = "process"
    address: str | None = None
    world: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from dfm2.sim.drone.warehouse import WarehouseConfig

        check_suite_config(self)
        check_perception(self.perception)
        world_config(WarehouseConfig, self)
        check_number_fields(self, ("calibration_s",), strict=True)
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
