"""What the slow loop reasons about and what a reasoner answers (paper §IV-B, §VI-A).

An :class:`Experience` is the multimodal log of one adversity event: a narrative,
the same facts as numbers, keyframes, and the candidate objects the robot's map
saw near the event. A :class:`CauseReasoner` (a VLM backend or the offline
reasoner) turns it into an :class:`Attribution`: ranked causes. A
:class:`HazardLister` is the anticipative counterpart used by the pro-active
baselines: it lists everything in view that common sense calls hazardous.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.monitor.buffer import Frame


@dataclass(frozen=True)
class Candidate:
    """An object the robot's perception found near an event.

    label: decoded natural-language label; position_m: world ENU centre;
    relative_m: position in the robot's body frame at onset (x forward, y left,
    z up); distance_m: distance from where the breach began; views: in how many
    of the event's frames perception found it; looks_like_cause: how much the
    object *looks* like a cause of the event's signal — the largest cosine, in the
    robot's encoder space, between its mean dense feature over its masks and the
    signal kind's mechanism phrases (None when no features were at hand): what a
    VLM sees in the pixels whatever the object is called; appearance: that unit mean
    feature (D,) itself (None without features) — what the agent grounds a cause it
    was told is this candidate with (:func:`~dfm2.agent.stages.cause_query`).
    """

    label: str
    position_m: tuple[float, float, float]
    relative_m: tuple[float, float, float]
    distance_m: float
    views: int = 1
    looks_like_cause: float | None = None
    appearance: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Keyframe:
    """A frame picked from the event window; role is one of "pre_onset", "onset",
    "peak", "offset"."""

    role: str
    frame: Frame


@dataclass(frozen=True)
class Experience:
    """The multimodal experience log of one event.

    signal_kind: "tracking_error" or "cov_trace"; narrative: text for a reasoner;
    facts: the same facts as JSON-able numbers and strings (peak and mean ν,
    duration, drift direction, …); keyframes; candidates; robot: a short
    description of the embodiment ("quadrotor", "wheeled robot").
    """

    event_id: str
    signal_kind: str
    narrative: str
    facts: dict[str, Any]
    keyframes: tuple[Keyframe, ...] = ()
    candidates: tuple[Candidate, ...] = ()
    robot: str = "quadrotor"
    onset_position_m: NDArray[np.float64] | None = None
    drift_direction_world: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class RankedCause:
    """One proposed cause: a short description ("industrial floor fan"), a
    confidence in [0, 1] and the reasoner's rationale."""

    description: str
    confidence: float
    rationale: str = ""


@dataclass(frozen=True, kw_only=True)
class BackendReply:
    """What one reasoner or lister call returned besides its items: the keyword-only
    fields :class:`Attribution` and :class:`~dfm2.reasoning.vlm_config.HazardListing`
    share (each puts its items and ``backend`` first, positionally).

    raw_response: the model's answer text; latency_s: wall time of the call [s]; ok:
    False when the backend failed (then ``error`` says why and the items are empty);
    extra: backend details (prompt version, model, requests, repair, token usage).
    """

    raw_response: str = ""
    latency_s: float = 0.0
    ok: bool = True
    error: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Attribution(BackendReply):
    """A reasoner's answer. ``ok`` is False when the backend failed (timeout, bad
    output after the repair retry, error); ``error`` says why, ``causes`` is empty."""

    causes: tuple[RankedCause, ...]
    backend: str


class CauseReasoner(ABC):
    """Post-hoc cause attribution for one experience; must never raise for a
    backend failure — it returns ``Attribution(ok=False, error=...)`` instead."""

    name: str = "reasoner"
    wall_time_is_latency: bool = True
    """Whether this backend's wall time per call is the latency a robot would see (a
    hosted or local VLM: yes; an offline stand-in for one: no — its milliseconds, or a
    first call's model load, say nothing about the model it stands for)."""

    @abstractmethod
    def infer(self, experience: Experience) -> Attribution:
        """Ranked causes of the event."""


@dataclass(frozen=True)
class ListedHazard:
    """An anticipated hazard: description, clearance radius [m] and confidence."""

    description: str
    clearance_m: float
    confidence: float = 1.0


class HazardLister(ABC):
    """Anticipative querying (LaC / FORTRESS style): everything in view that common
    sense calls hazardous to this robot, each with a clearance radius."""

    name: str = "lister"
    wall_time_is_latency: bool = True
    """As :attr:`CauseReasoner.wall_time_is_latency`."""

    @abstractmethod
    def list_hazards(
        self, frames: Sequence[Frame], visible_labels: Sequence[str], robot: str = "quadrotor"
    ) -> tuple[ListedHazard, ...]:
        """Hazards in the given view."""
