"""ExperienceAgent: one agent class for all six methods of Table I (§V, §VI-B).

Behaviour comes from the :class:`~dfm2.agent.config.AgentConfig`: the hazard term
the shared planner gets, whether the slow loop learns, whether hazards are listed
pre-emptively. The run follows :mod:`dfm2.agent.base`:

* **Calibration flight** (until ``MissionSpec.calibration_s`` of sim time, or the
  episode ends): the planner flies the reference with no hazard term, occupancy
  only; ν after ``calibration_warmup_s`` (the start-up lag, see
  :mod:`dfm2.eval.warehouse.flight`) is recorded and :func:`dfm2.monitor.calibrate` gives θ.
  Too few samples → θ = ``fallback_threshold_m`` and the reason in the summary.
* **Mission**: fast loop every tick (:class:`~dfm2.agent.fast_loop.FastLoop`), ν fed
  to the slow loop (:class:`~dfm2.agent.slow_loop.SlowLoop`) once armed; slow-loop
  results are merged into the danger library when their simulated latency has
  passed, their cause voxels seeded into the hazard map. At ``obs.done`` (or the
  next :meth:`reset` / :meth:`summary`) open events are closed and processed,
  pending results applied and online samples written back to the library.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.agent.base import Agent, MissionSpec
from dfm2.agent.config import AgentConfig
from dfm2.agent.fast_loop import FastLoop
from dfm2.agent.slow_loop import PendingResult, SlowLoop
from dfm2.agent.summary import GEOMETRY_ONLY_SPACE, build_summary
from dfm2.agent.targets import make_fit_target
from dfm2.disturbance import ShapePriorTable, VoxelKernelField
from dfm2.library import DangerLibrary
from dfm2.monitor import Calibration, CalibrationConfig, calibrate
from dfm2.perception import DenseLanguageEncoder
from dfm2.perception.objects import object_detector
from dfm2.planning import HazardCost, ReferencePath
from dfm2.reasoning.base import CauseReasoner, HazardLister
from dfm2.types import Observation, VelocityCommand


class ExperienceAgent(Agent):
    """Fast + slow loop agent (see module docstring); components may be injected."""

    def __init__(
        self,
        config: AgentConfig | None = None,
        *,
        encoder: DenseLanguageEncoder | None = None,
        library: DangerLibrary | None = None,
        reasoner: CauseReasoner | None = None,
        lister: HazardLister | None = None,
        shape_priors: ShapePriorTable | None = None,
    ) -> None:
        self.config = config or AgentConfig()
        if not isinstance(self.config, AgentConfig):
            raise ValueError(f"config: expected an AgentConfig, got {type(config).__name__}")
        c = self.config
        self.name = c.method
        self._target = make_fit_target(c.fit.fit_target, c)
        if encoder is None and c.needs_perception:
            encoder = c.encoder.build()
        self.encoder = encoder
        if library is not None and c.library_mode != "carry":
            raise ValueError(
                "library: a given library is only used with library_mode='carry' "
                f"(got {c.library_mode!r}, which starts every run with an empty one)"
            )
        self.library = library if library is not None else self._new_library()
        self.shape_priors = shape_priors if shape_priors is not None else ShapePriorTable()
        if reasoner is None and c.slow_loop:
            reasoner = c.reasoner.build()
        self.reasoner = reasoner
        if lister is None and c.anticipative:
            lister = c.lister.build()
        self.detector = object_detector(encoder, c.perception.vocabulary)
        self.fast = FastLoop(c, self.library, encoder, lister, self.detector)
        self.slow: SlowLoop | None = None
        if c.slow_loop and encoder is not None and reasoner is not None:
            self.slow = SlowLoop(
                c, encoder, self.library, reasoner, self.shape_priors, self.detector
            )
        self.mission: MissionSpec | None = None
        self._runs = 0
        self._start_run()

    def _new_library(self) -> DangerLibrary:
        if self.encoder is None:
            return DangerLibrary(GEOMETRY_ONLY_SPACE, 1)
        return DangerLibrary(self.encoder.encoder_id, self.encoder.embedding_dim)

    def _start_run(self) -> None:
        self.calibration: Calibration | None = None
        self.calibration_error: str | None = None
        self._cal_nus: list[float] = []
        self._cal_t0: float | None = None
        self._calibrated = False
        self._in_mission = False
        self._finished = False
        self._mission_t0 = 0.0
        self._step_ms: list[float] = []
        self._fast_ms: list[float] = []
        self._slow_s = 0.0
        self._instances: dict[int, dict[str, Any]] = {}
        self._errors: list[dict[str, Any]] = []
        self._last_t = 0.0

    # ------------------------------------------------------------------ Agent API
    def reset(self, mission: MissionSpec) -> None:
        if not isinstance(mission, MissionSpec):
            raise ValueError(f"mission: expected a MissionSpec, got {type(mission).__name__}")
        tol = mission.goal_tolerance_m
        if not (isinstance(tol, int | float) and np.isfinite(tol) and tol >= 0):
            raise ValueError(
                f"mission.goal_tolerance_m: must be a finite distance >= 0, got {tol!r}"
            )
        if self._in_mission:
            self._finish(self._last_t)
        self.mission = mission
        self._runs += 1
        if self.config.library_mode == "fresh" and self._runs > 1:
            self._replace_library(self._new_library())
            self.shape_priors = ShapePriorTable()
            if self.slow is not None:
                self.slow.priors = self.shape_priors
        if self.encoder is not None:  # load the text model now, not in a tick
            nothing = getattr(getattr(self.encoder, "config", None), "nothing_text", None)
            self.encoder.encode_text([nothing or "empty space"])
        ref = ReferencePath(mission.reference_waypoints_m)
        self.fast.reset(
            ref,
            perceive=False,
            robot_radius_m=float(mission.robot_radius_m),
            goal_tolerance_m=float(mission.goal_tolerance_m),
        )
        if self.slow is not None:
            self.slow.records, self.slow.failures = [], []
        self._start_run()
        if mission.calibration is not None:
            if not isinstance(mission.calibration, Calibration):
                raise ValueError(
                    "mission.calibration: expected a dfm2.monitor.Calibration, got "
                    f"{type(mission.calibration).__name__}"
                )
            self.calibration, self._calibrated = mission.calibration, True

    def _replace_library(self, library: DangerLibrary) -> None:
        self.library = library
        self.fast.library = library
        self.fast.fields.library = library
        if self.slow is not None:
            self.slow.library = library

    @property
    def calibrated(self) -> bool:
        return self._calibrated

    @property
    def tracking_error_m(self) -> float | None:
        """ν at the last :meth:`act` [m] (None before the first plan)."""
        return self.fast.last_nu

    def start_mission(self, observation: Observation) -> None:
        if self.mission is None:
            raise ValueError("mission: call reset(mission) before start_mission")
        if not self._calibrated:
            self._calibrate()
        m = self.mission
        self.fast.reset(
            ReferencePath(m.reference_waypoints_m),
            perceive=True,
            robot_radius_m=float(m.robot_radius_m),
            goal_tolerance_m=float(m.goal_tolerance_m),
        )
        self._mission_t0 = float(observation.t_s)
        self._last_t = float(observation.t_s)
        if self.slow is not None:
            assert self.calibration is not None or self.calibration_error is not None
            theta = (
                self.calibration
                if self.calibration is not None
                else self.config.monitor.fallback_threshold_m
            )
            self.slow.start(theta, self._mission_t0)
        self._online_stream = self._target.stream()
        self._in_mission = True
        self._finished = False

    def act(self, observation: Observation) -> VelocityCommand:
        if self.mission is None:
            raise ValueError("mission: call reset(mission) before act")
        if not self._in_mission:
            return self._calibration_step(observation)
        t0 = time.perf_counter()
        self._slow_s = 0.0
        cmd = self._mission_step(observation)
        total = time.perf_counter() - t0
        self._step_ms.append(1e3 * total)
        self._fast_ms.append(1e3 * (total - self._slow_s))
        return cmd

    # ------------------------------------------------------------------ phases
    def _calibration_step(self, obs: Observation) -> VelocityCommand:
        t = float(obs.t_s)
        if obs.frame is not None:
            self._guarded("perception", t, self.fast.on_frame, obs.frame)
        nu, _ = self._signal(obs)
        if self._cal_t0 is None:
            self._cal_t0 = t
        if nu is not None and t - self._cal_t0 >= self.config.monitor.calibration_warmup_s:
            self._cal_nus.append(nu)
        assert self.mission is not None
        if t - self._cal_t0 >= self.mission.calibration_s or obs.done:
            self._calibrate()
            return VelocityCommand()
        return self._control(obs, None)

    def _calibrate(self) -> None:
        try:
            floor = CalibrationConfig(min_threshold=self.config.monitor.min_threshold_m)
            self.calibration = calibrate(np.asarray(self._cal_nus, dtype=float), floor)
        except ValueError as exc:
            self.calibration_error = str(exc)
        self._calibrated = True

    def _mission_step(self, obs: Observation) -> VelocityCommand:
        t = float(obs.t_s)
        self._last_t = t
        state, fast, slow = obs.state, self.fast, self.slow
        feats = None
        if obs.frame is not None:
            feats = self._guarded("perception", t, fast.on_frame, obs.frame)
        if slow is not None and obs.frame is not None:
            self._guarded("buffer", t, slow.push_frame, obs.frame, feats)
        nu, x_plan = self._signal(obs)
        if fast.term.observes and slow is not None and nu is not None and t >= slow.armed_from_s:
            theta = float(slow.detector.config.theta_on)
            if self._guarded("hazard", t, fast.term.observe, t, state.position_m, nu, theta):
                fast.mark_dirty()
        if slow is not None and nu is not None:
            t0 = time.perf_counter()
            slow.observe(t, state.position_m, x_plan, nu)
            for p in slow.due(t):
                self._apply(p, t)
            self._slow_s += time.perf_counter() - t0
        hazard = None
        if fast.term.builds_cost or slow is not None:
            hazard = self._guarded("hazard", t, fast.hazard, t)
        self._note_instances()
        if nu is not None and slow is not None and t >= slow.armed_from_s:
            x_fit = x_plan if self.config.fit.fit_positions == "plan" else state.position_m
            released = self._online_stream.push(t, x_fit, nu)
            for x_s, d_s in released:
                fast.fields.observe(x_s, d_s, fast.tracks)
        cmd = self._control(obs, hazard)
        if obs.done:
            t0 = time.perf_counter()
            self._finish(t)
            self._slow_s += time.perf_counter() - t0
        return cmd

    # ------------------------------------------------------------------ embodiment hooks
    def _signal(self, obs: Observation) -> tuple[float | None, NDArray[np.float64]]:
        """(ν, x_plan) of this tick: the quadrotor's tracking error against its committed
        plan. Another embodiment overrides this (the ground robot: ν = Tr(Σ_pose))."""
        nu, x_plan = self.fast.tracking_error(obs.state, float(obs.t_s))
        self._planned_position_m = None if nu is None else np.array(x_plan, dtype=float)
        return nu, x_plan

    def _control(self, obs: Observation, hazard: HazardCost | None) -> VelocityCommand:
        """The command of this tick: the shared trajectory-library planner's step."""
        return self.fast.step(obs.state, float(obs.t_s), hazard)

    def _guarded(self, stage: str, t_s: float, fn: Any, *args: Any) -> Any:
        """``fn(*args)``, or None after recording the error: a bad frame or a broken
        hazard term degrades the robot to geometry-only for that tick, never stops it."""
        try:
            return fn(*args)
        except Exception as exc:
            if len(self._errors) < 100:
                self._errors.append(
                    {"stage": stage, "t_s": round(t_s, 3), "error": f"{type(exc).__name__}: {exc}"}
                )
            return None

    def _apply(self, pending: PendingResult, t_s: float) -> None:
        rec = pending.record
        try:
            stored = self.library.add_or_merge(pending.entry, self.config.fit.merge_similarity)
            rec["entry_id"] = stored.entry_id
            rec["merged"] = stored.entry_id != pending.entry.entry_id
            rec["applied_at_s"] = float(t_s)
            self.fast.seed_cause(stored.entry_id, pending.entry.cause_centers_m, t_s)
        except Exception as exc:  # a library failure must not stop the robot
            rec["ok"] = False
            rec["failure"] = {"stage": "library", "error": f"{type(exc).__name__}: {exc}"}
            self._errors.append({"event": rec.get("index"), **rec["failure"]})
        self.fast.mark_dirty()

    def _note_instances(self) -> None:
        ids = self.library.entry_ids
        for tr in self.fast.tracks:
            info = self._instances.setdefault(tr.track_id, {"first_seen_s": tr.first_seen_s})
            info.update(
                entry_id=ids[tr.entry_index] if tr.entry_index < len(ids) else None,
                seeded=tr.seeded,
                n_voxels=tr.n_voxels,
                centroid_m=[round(float(v), 3) for v in tr.centroid_m],
            )

    def _finish(self, t_s: float) -> None:
        if self._finished or not self._in_mission:
            return
        self._finished = True
        if self.slow is not None:
            for p in self.slow.finish(t_s):
                self._apply(p, t_s)
        try:
            self.fast.fields.write_back()
        except Exception as exc:
            self._errors.append({"stage": "write_back", "error": f"{type(exc).__name__}: {exc}"})

    def hazard_fields(self) -> list[VoxelKernelField]:
        """The transferred field of every hazard instance on the current map (plots)."""
        return self.fast.fields.fields_for(self.fast.tracks)

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict[str, Any]:
        if self._in_mission:
            self._finish(self._last_t)
        return build_summary(self)
