"""What both worlds share around an episode: argument checks on ``reset`` and ``step``
and closing the pybullet clients when the world goes away."""

from __future__ import annotations

import contextlib
import numbers
from typing import Any

from dfm2.types import Frame, Observation, RobotState, VelocityCommand


def check_seed(seed: object) -> int:
    """``seed`` as an int; refused unless it is an integer >= 1 (PyFlyt treats 0 as
    none, and one rule for both worlds keeps their seeds interchangeable)."""
    if (
        isinstance(seed, bool)
        or not isinstance(seed, numbers.Real)
        or int(seed) != seed
        or seed < 1
    ):
        raise ValueError(f"seed: must be an integer >= 1 (PyFlyt treats 0 as none), got {seed!r}")
    return int(seed)


class EpisodeWorld:
    """Base of a simulated world: one scenario at a time, ``reset`` then ``step`` until
    the observation says done. Subclasses set ``scenario`` and ``_outcome`` and
    implement :meth:`close`."""

    scenario: Any = None  # the embodiment's scenario; its robot has max_speed_mps
    _outcome = "running"

    def close(self) -> None:  # pragma: no cover - every world overrides it
        """Release the world's pybullet clients (also done by the next reset)."""
        raise NotImplementedError

    def _checked_command(self, command: object) -> VelocityCommand:
        """The step's command, validated and clipped to the robot's speed limit; refused
        when no episode is running or it is not a :class:`VelocityCommand`."""
        if not self._ready():
            raise ValueError("world: call reset(scenario, seed) before step")
        if self._outcome != "running":
            raise ValueError(f"world: the episode has ended ({self._outcome}); call reset")
        if not isinstance(command, VelocityCommand):
            raise ValueError(f"command: expected VelocityCommand, got {type(command).__name__}")
        return command.validated(self.scenario.robot.max_speed_mps)

    def _observation(
        self, t_s: float, state: RobotState, frame: Frame | None, **fields: Any
    ) -> Observation:
        """This step's observation; done, crashed and outcome follow ``_outcome``."""
        return Observation(
            t_s=t_s,
            state=state,
            frame=frame,
            done=self._outcome != "running",
            crashed=self._outcome == "crash",
            outcome=self._outcome,
            **fields,
        )

    def _ready(self) -> bool:
        """A scenario is built (reset was called and the world not closed since)."""
        return self.scenario is not None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # the interpreter may be shutting down
            self.close()
