"""The slow loop (paper §IV-B – §IV-D): from a closed adversity event to a library entry.

Per closed event (the breach detector fed with ν every control tick) whose peak is
at least ``min_event_peak_ratio`` × θ (weaker ones are recorded, not reasoned about:
the robot's own manoeuvres — a climb and descent, braking at the goal — reach
≈ 1.5–2 θ):

1. frames around the event from the ring buffer → :class:`Experience` (narrative,
   keyframes, candidates): the candidates are the objects the agent's
   :class:`~dfm2.perception.ObjectDetector` finds in every ``candidate_stride``-th
   event frame, fused over views (:func:`~dfm2.reasoning.experience.candidates_from_detections`);
   without a detector the reasoner gets none;
2. the cause reasoner ranks causes (run synchronously here, but *scheduled*: see
   below); the top cause is grounded by the named candidate's own appearance (its
   mean dense feature over its masks), or by its description's text embedding when
   it is no candidate perception measured (:func:`~dfm2.agent.stages.cause_query`);
3. cause localisation (Eq. 2) on up to ``localisation_frames`` event frames (their
   depth restricted to each cell's majority surface; s_p threshold max(absolute,
   relative × best cell similarity)) → cause embedding e and cause voxels V nearest
   the breach onset, refused when wider than ``max_cause_extent_m`` (structure,
   not a hazard) or farther than ``max_cause_distance_m`` from the event;
4. a field on V from the (x, ν) samples of ``fit_window_pre_s`` before onset up to
   the event's close, x = x_plan(t) by default (``fit_positions``); see
   :func:`~dfm2.agent.learning.fit_cause_field`;
   A field that does not explain the event — A ≤ 0, its largest predicted excess
   over its floor at the event's samples below ``min_field_excess`` × θ, or a
   clearly negative floor (ν ≥ 0: no sample outside its reach;
   :func:`~dfm2.agent.stages.check_field`) — is refused: whatever was named, its
   voxels do not account for the breach;
5. a :class:`DangerEntry` ready to be merged into the library.

Latency model: the event reaches the slow loop when the detector closes it (its
offset + the merge gap); its result takes effect at that time + the reasoner's
latency (``reasoner_latency_s``, or the Attribution's measured ``latency_s`` but at
least ``min_model_latency_s``) in
*simulation time*: :meth:`SlowLoop.due` hands results over only once the sim clock
has passed it. Every stage is guarded: a failure is recorded in the event's record
and in :attr:`SlowLoop.failures`, and the loop carries on.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.agent.config import AgentConfig, simulated_latency_s
from dfm2.agent.learning import field_summary, fit_cause_field
from dfm2.agent.stages import (
    StageError,
    attribution_record,
    cause_query,
    check_field,
    localisation_views,
    localise_event,
)
from dfm2.agent.targets import make_fit_target
from dfm2.disturbance import ShapePriorTable
from dfm2.library import DangerEntry, DangerLibrary
from dfm2.monitor import BreachDetector, BufferConfig, Calibration, DetectorConfig, FrameRingBuffer
from dfm2.monitor.buffer import Frame
from dfm2.monitor.events import AdversityEvent
from dfm2.perception import DenseFeatures, DenseLanguageEncoder, ObjectDetector
from dfm2.reasoning.base import CauseReasoner
from dfm2.reasoning.experience import build_experience, detected_candidates
from dfm2.reasoning.signal_kinds import signal_kind as lookup_signal_kind

SIGNAL_KIND = "tracking_error"


@dataclass
class PendingResult:
    """A slow-loop result waiting for its simulated latency to pass."""

    ready_at_s: float
    entry: DangerEntry
    record: dict[str, Any]


class SlowLoop:
    """Detector, ring buffer, (x, ν) history and the event → entry pipeline.

    ``signal_kind`` names the monitored signal in narratives and library entries
    (``"tracking_error"``; the ground robot's agent sets ``"cov_trace"``).
    """

    signal_kind: str = SIGNAL_KIND

    def __init__(
        self,
        config: AgentConfig,
        encoder: DenseLanguageEncoder,
        library: DangerLibrary,
        reasoner: CauseReasoner,
        priors: ShapePriorTable,
        detector: ObjectDetector | None = None,
    ) -> None:
        self.config, self.encoder, self.library = config, encoder, library
        self.reasoner, self.priors, self.objects = reasoner, priors, detector
        self.target = make_fit_target(config.fit.fit_target, config)
        self.records: list[dict[str, Any]] = []
        self.failures: list[dict[str, Any]] = []
        phrases = lookup_signal_kind(self.signal_kind).mechanism_phrases
        # what a candidate's look is compared with: the mechanism phrases in the encoder's space
        self._cause_texts = encoder.encode_text(list(phrases)) if phrases else None
        self.start(1.0, 0.0)

    def start(self, threshold: float | Calibration, t0_s: float) -> None:
        """A new mission: detector with θ, empty buffer and history, armed after warm-up."""
        c = self.config
        self.detector = BreachDetector(
            DetectorConfig(
                threshold,
                min_duration_s=c.monitor.detector_min_duration_s,
                merge_gap_s=c.monitor.detector_merge_gap_s,
            )
        )
        self.buffer = FrameRingBuffer(BufferConfig(max_frames=c.monitor.buffer_max_frames))
        self._features: dict[float, DenseFeatures] = {}
        self._history: deque[tuple[float, NDArray[np.float64], float]] = deque(maxlen=20_000)
        self.armed_from_s = float(t0_s) + c.monitor.calibration_warmup_s
        self._pending: list[PendingResult] = []

    def push_frame(self, frame: Frame, features: DenseFeatures | None) -> None:
        """Keep a frame (and its features, if the fast loop computed them)."""
        self.buffer.push(frame)
        if features is not None:
            self._features[float(frame.t_s)] = features
        if len(self._features) > len(self.buffer):
            oldest = self.buffer.frames[0].t_s
            self._features = {t: f for t, f in self._features.items() if t >= oldest}

    def observe(
        self, t_s: float, x_obs: NDArray[np.float64], x_plan: NDArray[np.float64], nu: float
    ) -> int:
        """One ν sample (every control tick); processes events the detector closed.
        Returns the number of events closed."""
        x_fit = x_plan if self.config.fit.fit_positions == "plan" else x_obs
        self._history.append((float(t_s), np.asarray(x_fit, dtype=float).copy(), float(nu)))
        if t_s < self.armed_from_s:
            return 0
        events = self.detector.update(t_s, nu, x_obs, x_plan)
        for ev in events:
            self._process(ev, float(t_s))
        return len(events)

    def due(self, t_s: float) -> list[PendingResult]:
        """Results whose latency has passed at sim time ``t_s``."""
        ready = [p for p in self._pending if p.ready_at_s <= t_s + 1e-9]
        self._pending = [p for p in self._pending if p.ready_at_s > t_s + 1e-9]
        return ready

    def finish(self, t_s: float) -> list[PendingResult]:
        """End of the mission: close open events, process them, return *every*
        pending result (the time between missions lets them all arrive)."""
        for ev in self.detector.flush():
            self._process(ev, float(t_s))
        out, self._pending = self._pending, []
        return out

    # ------------------------------------------------------------------ pipeline
    def _process(self, event: AdversityEvent, closed_at_s: float) -> None:
        t0 = time.perf_counter()
        rec: dict[str, Any] = {
            "index": len(self.records),
            "onset_s": event.onset_s,
            "offset_s": event.offset_s,
            "duration_s": event.duration_s,
            "peak_nu": event.peak_nu,
            "peak_t_s": event.peak_t_s,
            "truncated": event.truncated,
            "closed_at_s": closed_at_s,
            "ok": False,
        }
        self.records.append(rec)
        try:
            entry = self._entry_for(event, closed_at_s, rec)
        except StageError as exc:
            if exc.stage == "skip":
                rec["skipped"] = str(exc)
            else:
                self._fail(rec, exc.stage, str(exc))
            entry = None
        except Exception as exc:  # never let the slow loop stop the robot
            self._fail(rec, rec.get("stage", "unknown"), f"{type(exc).__name__}: {exc}")
            entry = None
        rec.pop("stage", None)
        rec["slow_loop_ms"] = 1e3 * (time.perf_counter() - t0)
        if entry is not None:
            rec["ok"] = True
            self._pending.append(PendingResult(rec["ready_at_s"], entry, rec))

    def _fail(self, rec: dict[str, Any], stage: str, message: str) -> None:
        rec["failure"] = {"stage": stage, "error": message}
        self.failures.append({"event": rec["index"], "stage": stage, "error": message})

    def _entry_for(
        self, event: AdversityEvent, closed_at_s: float, rec: dict[str, Any]
    ) -> DangerEntry:
        c = self.config
        theta = self.detector.config.theta_on
        if event.peak_nu < c.slow.min_event_peak_ratio * theta:
            raise StageError(
                "skip",
                f"weak event: peak ν {event.peak_nu:.3f} < {c.slow.min_event_peak_ratio}·θ "
                f"({theta:.3f}); not reasoned about",
            )
        rec["stage"] = "experience"
        frames = self.buffer.frames_for_event(
            event, c.slow.event_pre_onset_s, c.slow.event_post_offset_s
        )
        if not frames:
            raise StageError("experience", "no frames in the ring buffer around the event")
        exp = build_experience(
            event,
            self.signal_kind,
            frames,
            event_id=f"event-{rec['index']}",
            robot=c.robot,
        )
        if self.objects is not None and exp.onset_position_m is not None:
            heading = float(exp.facts.get("heading_rad", 0.0))
            views = frames[:: c.slow.candidate_stride]
            cands = detected_candidates(
                views,
                self.objects,
                exp.onset_position_m,
                heading,
                features=[self._features.get(float(f.t_s)) for f in views],
                cause_texts=self._cause_texts,
            )
            exp = replace(exp, candidates=cands)
        rec["narration"] = exp.narrative
        rec["candidates"] = [cd.label for cd in exp.candidates]

        rec["stage"] = "reason"
        att = self.reasoner.infer(exp)
        latency = simulated_latency_s(
            att.latency_s,
            c.reasoner.latency_s,
            c.min_model_latency_s,
            measured_is_latency=self.reasoner.wall_time_is_latency,
        )
        rec["attribution"] = attribution_record(att)
        if not att.ok:
            raise StageError("reason", f"reasoner failed: {att.error}")
        if not att.causes:
            raise StageError("reason", "the reasoner named no cause")
        description = att.causes[0].description
        rec["cause"] = description
        rec["latency_s"] = latency
        rec["ready_at_s"] = closed_at_s + latency

        rec["stage"] = "localise"
        views = localisation_views(frames, event.offset_s, c.slow.localisation_frames)
        pairs = [(self._features_of(f), f) for f in views]
        query = cause_query(description, exp.candidates, self.encoder.encode_text)
        loc = localise_event(description, query, pairs, event, exp.onset_position_m, c, rec)

        rec["stage"] = "fit"
        t, X, d = self._samples(event.onset_s - c.fit.fit_window_pre_s, closed_at_s)
        d = self.target.batch(t, d)
        if len(d) < 2:
            raise StageError("fit", f"only {len(d)} (x, ν) samples around the event")
        field, info = fit_cause_field(
            description,
            loc.embedding,
            loc.voxel_centers_m,
            X,
            d,
            self.library,
            self.priors,
            c,
            self.signal_kind,
        )
        rec["fit"] = {**info, **(field_summary(field) or {})}
        check_field(description, field, X, theta, c, rec)

        rec["stage"] = "entry"
        return DangerEntry(
            description=description,
            embedding=loc.embedding,
            encoder_id=self.encoder.encoder_id,
            signal_kind=self.signal_kind,
            field=field.to_params(),
            cause_centers_m=loc.voxel_centers_m,
            label=description,
            metadata={
                "event_onset_s": float(event.onset_s),
                "peak_nu": float(event.peak_nu),
                "fit_mode": info["mode"],
            },
        )

    def _features_of(self, frame: Frame) -> DenseFeatures:
        f = self._features.get(float(frame.t_s))
        return f if f is not None else self.encoder.encode_frame(frame)

    def _samples(self, t0_s: float, t1_s: float) -> tuple[NDArray[np.float64], ...]:
        """(t (N,), x (N, 3), ν (N,)) of the history between t0_s and t1_s."""
        rows = [r for r in self._history if t0_s <= r[0] <= t1_s]
        if not rows:
            return np.zeros(0), np.zeros((0, 3)), np.zeros(0)
        t = np.array([r[0] for r in rows])
        return t, np.stack([r[1] for r in rows]), np.array([r[2] for r in rows])
