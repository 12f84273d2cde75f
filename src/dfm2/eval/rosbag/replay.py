"""Run dfm2's experience pipeline on a log: what the slow loop makes of a recorded
mission (events, narration, attributed causes, localised cause voxels, fitted fields,
danger-library entries) without flying it again.

The log's trajectory is what happened; the agent only watches. :class:`LogReplayAgent`
is the :class:`~dfm2.agent.ExperienceAgent` with two hooks replaced: the tracking
error ν is the distance from the log's setpoint at each step (the setpoint the robot
tracked then), and no command is planned. Every other stage — perception on each frame,
the semantic map, re-identification, event detection against θ, the reasoner, cause
localisation, the field fit, the library — is the online agent's own code.

θ comes from the log's recorded calibration, a given θ, or a calibration on the log's
first seconds (for a real robot's log, which carries none). The simulated perception
model replays a simulator's log (its ``/dfm2/truth/*`` topics stand for the world);
any other registered encoder replays any log.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.agent import AgentConfig, ExperienceAgent
from dfm2.agent.base import Agent, MissionSpec
from dfm2.eval.rosbag.read import BagError, MissionLog
from dfm2.library import DangerLibrary
from dfm2.monitor import Calibration, calibrate
from dfm2.perception import DenseLanguageEncoder
from dfm2.planning import HazardCost
from dfm2.types import Observation, RobotState, VelocityCommand

_SAME_STAMP_S = 1e-6


class LogReplayAgent(ExperienceAgent):
    """The experience agent watching a log (module docstring)."""

    def __init__(self, config: AgentConfig, log: MissionLog, **components: Any) -> None:
        super().__init__(config, **components)
        self.fast.plans = False
        self._setpoint_t_s = np.asarray(log.setpoint_t_s, dtype=float)
        self._setpoint_m = np.asarray(log.setpoint_m, dtype=float).reshape(-1, 3)

    def _signal(self, obs: Observation) -> tuple[float | None, NDArray[np.float64]]:
        """ν = distance from the latest setpoint at or before this step (None before
        the first)."""
        x = np.asarray(obs.state.position_m, dtype=float)
        k = int(np.searchsorted(self._setpoint_t_s, float(obs.t_s) + _SAME_STAMP_S)) - 1
        if k < 0:
            self._planned_position_m = None
            self.fast.last_nu = None
            return None, x.copy()
        x_plan = self._setpoint_m[k].copy()
        nu = float(np.linalg.norm(x - x_plan))
        self._planned_position_m, self.fast.last_nu = x_plan, nu
        return nu, x_plan

    def _control(self, obs: Observation, hazard: HazardCost | None) -> VelocityCommand:
        """No command: the log's robot has already flown."""
        return VelocityCommand()

    def look(self, obs: Observation) -> None:
        """ν and the setpoint of a sample the agent does not act on (the log's last),
        for what plots and recordings show; the detector and the maps never see it."""
        self._signal(obs)


def log_observations(log: MissionLog) -> Iterator[Observation]:
    """One observation per odometry sample; a camera frame joins the first sample at
    or after its stamp; the last observation is ``done``."""
    t = log.t_s
    frame_at: dict[int, Any] = {}
    for f in log.frames:
        k = int(np.searchsorted(t, float(f.t_s) - _SAME_STAMP_S))
        if k < len(t):
            frame_at.setdefault(k, f)
    cov = log.pose_covariance
    for k in range(len(t)):
        state = RobotState(
            position_m=log.position_m[k],
            velocity_mps=log.velocity_mps[k],
            attitude_rpy_rad=log.attitude_rpy_rad[k],
            angular_velocity_radps=log.angular_velocity_radps[k],
            pose_covariance=None if cov is None else cov[k],
        )
        last = k == len(t) - 1
        yield Observation(
            float(t[k]), state, frame_at.get(k), done=last, outcome="log end" if last else "running"
        )


def log_calibration(
    log: MissionLog, theta_m: float | None = None, calibrate_s: float | None = None
) -> Calibration:
    """θ for a replay: ``theta_m`` if given, else a calibration on the log's first
    ``calibrate_s`` seconds of ν (if given), else the log's recorded calibration."""
    if theta_m is not None:
        if not (np.isfinite(theta_m) and theta_m > 0):
            raise ValueError(f"--theta: a threshold > 0 [m], got {theta_m!r}")
        return Calibration(float(theta_m), 0.0, 0.0, float(theta_m), 0.0, 0.0, 0.0, 0)
    if calibrate_s is not None:
        end = log.t_s[0] + float(calibrate_s)
        sp_k = np.searchsorted(log.setpoint_t_s, log.t_s + _SAME_STAMP_S) - 1
        ok = (sp_k >= 0) & (log.t_s <= end)
        nu = np.linalg.norm(log.position_m[ok] - log.setpoint_m[sp_k[ok]], axis=1)
        try:
            return calibrate(nu)
        except ValueError as exc:
            raise ValueError(f"--calibrate-s {calibrate_s}: {exc}") from None
    if log.calibration is not None:
        return Calibration.from_dict(log.calibration)
    raise BagError(
        "the log records no calibration: give a threshold (--theta M) or calibrate on its "
        "first seconds (--calibrate-s S, a stretch with nothing disturbing the robot)"
    )


@dataclass(frozen=True)
class ReplayResult:
    """A replay's agent summary (as ``dfm2 demo``'s), θ [m] and ν per step."""

    summary: dict[str, Any]
    theta_m: float
    t_s: NDArray[np.float64]
    nu_m: NDArray[np.float64]


def replay_log(
    log: MissionLog,
    config: AgentConfig,
    calibration: Calibration,
    library: DangerLibrary | None = None,
    encoder: DenseLanguageEncoder | None = None,
    on_step: Callable[[Observation, Agent], None] | None = None,
) -> ReplayResult:
    """Run the experience pipeline of ``config`` over ``log`` (module docstring), with
    a given ``library`` (and the ``encoder`` it was made for) or the config's own;
    ``on_step(obs, agent)`` sees every observation right after the agent acted on it
    (as a flown mission's, :func:`dfm2.eval.warehouse.mission.fly_mission`).

    The agent acts on every sample but the log's last, which ends the mission: a
    flown mission's agent never acts on the observation that ends it (the recorder
    writes it), so a recorded mission replays with the online run's samples — the
    same events, peaks and fits, not one sample more."""
    if len(log.setpoint_t_s) == 0:
        raise BagError("the log has no setpoints: the tracking error ν needs them")
    agent = LogReplayAgent(config, log, library=library, encoder=encoder)
    if getattr(agent.encoder, "bind", None) is not None:
        log = _with_simulator_times(log)
        agent.encoder.bind(_scene_truth(log))  # type: ignore[union-attr]
    waypoints = log.position_m[:: max(1, len(log.t_s) // 50)]
    spec = MissionSpec(
        reference_waypoints_m=np.vstack([waypoints, log.position_m[-1:]]),
        goal_m=log.position_m[-1].copy(),
        calibration=calibration,
    )
    agent.reset(spec)
    ts, nus = [], []
    for k, obs in enumerate(log_observations(log)):
        if k == 0:
            agent.start_mission(obs)
        if obs.done:  # as in a flight: the observation that ends it is the world's last
            agent.look(obs)  # word, recorded but never acted on (fly_mission)
        else:
            agent.act(obs)
        if on_step is not None:
            on_step(obs, agent)
        nu = agent.tracking_error_m
        ts.append(obs.t_s)
        nus.append(0.0 if nu is None else float(nu))
    return ReplayResult(
        agent.summary(), float(calibration.threshold), np.asarray(ts), np.asarray(nus)
    )


def _with_simulator_times(log: MissionLog) -> MissionLog:
    """The log with each frame's time the simulator's exact float (``truth_times``):
    the simulated perception model draws by it, and a nanosecond stamp rounds it."""
    frames = [replace(f, t_s=log.truth_times.get(float(f.t_s), f.t_s)) for f in log.frames]
    labels = {log.truth_times.get(t, t): v for t, v in log.truth_labels.items()}
    return replace(log, frames=frames, truth_labels=labels)


def _scene_truth(log: MissionLog) -> Any:
    """The simulated perception model's world, rebuilt from a simulator log's truth."""
    from dfm2.sim.core.geometry import BoxSet
    from dfm2.sim.core.truth import SceneTruth

    if not (log.truth_labels and log.truth_names and log.truth_boxes):
        raise BagError(
            "encoder sim-perception: the simulated perception model replays a simulator "
            "log only (its /dfm2/truth/labels, label_names and boxes topics); this log "
            "has none — pick a real encoder (--encoder siglip, naradio, …)"
        )
    b = log.truth_boxes
    boxes = BoxSet(
        np.asarray(b["centers_m"], float).reshape(-1, 3),
        np.asarray(b["sizes_m"], float).reshape(-1, 3),
        np.asarray(b["yaws_rad"], float).reshape(-1),
    )
    truth = SceneTruth(capacity_frames=len(log.frames) + 1)
    truth.reset(log.truth_names, boxes)
    for f in log.frames:
        labels = log.truth_labels.get(float(f.t_s))
        if labels is not None:
            truth.record(f.t_s, labels, f.T_world_cam)
    return truth
