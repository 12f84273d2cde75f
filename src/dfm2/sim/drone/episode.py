"""Per-step ground truth of an episode and its result record."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.episode import EpisodeRecord, StepLog, last_time_s, path_length_m

if TYPE_CHECKING:
    from dfm2.sim.drone.scenario import Scenario
    from dfm2.types import RobotState


@dataclass
class EpisodeLog(StepLog):
    """Ground truth at every ``step``: time, position, velocity, command, wind at the
    drone, clearance of the body centre to the nearest obstacle and whether the
    physical body touched anything (lists; :meth:`arrays` stacks them: t_s (T,),
    position_m (T, 3), velocity_mps (T, 3), yaw_rad (T,), command (T, 4) [vx, vy, vz,
    yaw_rate], wind_mps (T, 3), clearance_m (T,), physical_contact (T,) 1.0 where
    pybullet reported a contact of the body)."""

    t_s: list[float] = field(default_factory=list)
    position_m: list[NDArray[np.float64]] = field(default_factory=list)
    velocity_mps: list[NDArray[np.float64]] = field(default_factory=list)
    yaw_rad: list[float] = field(default_factory=list)
    command: list[NDArray[np.float64]] = field(default_factory=list)
    wind_mps: list[NDArray[np.float64]] = field(default_factory=list)
    clearance_m: list[float] = field(default_factory=list)
    physical_contact: list[float] = field(default_factory=list)

    def append(
        self,
        t_s: float,
        state: RobotState,
        command: NDArray[np.float64],
        wind_mps: NDArray[np.float64],
        clearance_m: float,
        physical_contact: bool = False,
    ) -> None:
        """Record one step."""
        self.t_s.append(float(t_s))
        self.position_m.append(np.array(state.position_m, dtype=float))
        self.velocity_mps.append(np.array(state.velocity_mps, dtype=float))
        self.yaw_rad.append(state.yaw_rad)
        self.command.append(np.array(command, dtype=float))
        self.wind_mps.append(np.array(wind_mps, dtype=float))
        self.clearance_m.append(float(clearance_m))
        self.physical_contact.append(float(physical_contact))


@dataclass(frozen=True)
class EpisodeResult(EpisodeRecord):
    """How an episode ended and what it cost."""

    outcome: str  # "goal", "crash", "out_of_bounds", "timeout"
    duration_s: float
    path_length_m: float
    crash_label: str | None
    min_clearance_m: float
    max_wind_mps: float
    scenario: str

    @classmethod
    def from_log(
        cls, log: EpisodeLog, outcome: str, crash_label: str | None, scenario: Scenario
    ) -> EpisodeResult:
        """Summarise a finished log."""
        a = log.arrays()
        wind = a["wind_mps"].reshape(-1, 3)
        return cls(
            outcome=outcome,
            duration_s=last_time_s(a["t_s"]),
            path_length_m=path_length_m(a["position_m"].reshape(-1, 3)),
            crash_label=crash_label,
            min_clearance_m=float(a["clearance_m"].min()) if len(a["clearance_m"]) else np.inf,
            max_wind_mps=float(np.linalg.norm(wind, axis=1).max()) if len(wind) else 0.0,
            scenario=scenario.name,
        )
