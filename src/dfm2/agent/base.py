"""The agent interface: what a world (simulator, ROS node, log replayer) drives.

A run has two phases, as in §III-A: a short calibration flight in a hazard-free
stretch, during which the agent flies its plan and records ν to calibrate θ, and
the mission, during which the fast loop flies and the slow loop learns::

    agent.reset(mission)
    obs = world.reset(nominal_scenario, seed)        # hazard-free copy of the world
    while not agent.calibrated:
        obs = world.step(agent.act(obs))
    obs = world.reset(scenario, seed)
    agent.start_mission(obs)
    while not obs.done:
        obs = world.step(agent.act(obs))
    agent.summary()
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.monitor import Calibration
from dfm2.types import Observation, VelocityCommand


@dataclass(frozen=True)
class MissionSpec:
    """What the agent is told about its mission.

    reference_waypoints_m: (W, 3) global reference path, world ENU [m] (start first);
    goal_m: (3,); goal_tolerance_m: the mission counts as done within this distance
    of the goal [m]; robot_radius_m: collision envelope; max_speed_mps: speed limit;
    calibration_s: length of the calibration flight [s];
    calibration: a θ calibrated beforehand (e.g. one nominal flight shared by every
    method of a benchmark trial — the flight does not depend on the method): the
    agent then starts calibrated and skips its own calibration flight.
    """

    reference_waypoints_m: NDArray[np.float64]
    goal_m: NDArray[np.float64]
    goal_tolerance_m: float = 0.5
    robot_radius_m: float = 0.25
    max_speed_mps: float = 1.5
    calibration_s: float = 10.0
    calibration: Calibration | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class Agent(ABC):
    """Fast loop (act) and slow loop (learning from events) of one method."""

    name: str = "agent"

    @abstractmethod
    def reset(self, mission: MissionSpec) -> None:
        """Start a new run: forget the map and the plan, keep the danger library
        (unless the method is configured otherwise), begin calibrating."""

    @property
    @abstractmethod
    def calibrated(self) -> bool:
        """Whether θ has been calibrated for this run."""

    @abstractmethod
    def start_mission(self, observation: Observation) -> None:
        """Switch from the calibration flight to the mission (the world was reset)."""

    @abstractmethod
    def act(self, observation: Observation) -> VelocityCommand:
        """One control step."""

    @abstractmethod
    def summary(self) -> dict[str, Any]:
        """JSON-able facts of the run: θ, events, causes, fitted fields, library size…"""

    @property
    def tracking_error_m(self) -> float | None:
        """ν at the last step: distance from the plan position the agent committed to
        (None before a plan exists). Benchmarks integrate it into the cumulative
        disturbance; agents set ``self._tracking_error_m`` in ``act``."""
        return getattr(self, "_tracking_error_m", None)

    @property
    def planned_position_m(self) -> NDArray[np.float64] | None:
        """(3,) world position [m] the committed plan prescribed at the last step — the
        setpoint ν is measured against (None before a plan exists, or for an agent
        without one). Recorders write it as the setpoint of that step."""
        return getattr(self, "_planned_position_m", None)
