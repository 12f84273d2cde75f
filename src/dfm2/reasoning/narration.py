"""Event narration: what went wrong, in numbers and in words (paper §IV-B, Fig. 3).

From an :class:`~dfm2.monitor.events.AdversityEvent` the narrator computes peak and
mean ν, duration, rise rate, the curvature of the executed path, the drift of the
robot away from its plan (world compass direction and robot-frame direction) and
where on the plan the breach began, and renders them as a short narrative plus
the same facts as JSON-able values, e.g.

    "While flying east along its plan at 1.5 m/s, the quadrotor was pushed 0.62 m
     to its left (north) over 1.8 s; tracking error peaked at 0.62 m (4.1× the
     0.15 m threshold) 1.1 s after onset, rising at up to 0.9 m/s."

Signals that are not a push (``SignalKind.displaces`` False: covariance-trace
events) get their own wording ("pose uncertainty rose 4.2× while
turning left facing north-east …"). World frame ENU: +x east, +y north.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.monitor.events import AdversityEvent
from dfm2.reasoning.signal_kinds import signal_kind as lookup_signal_kind

_COMPASS = (
    "east",
    "north-east",
    "north",
    "north-west",
    "west",
    "south-west",
    "south",
    "south-east",
)
_BODY = (
    "ahead",
    "ahead-left",
    "left",
    "behind-left",
    "behind",
    "behind-right",
    "right",
    "ahead-right",
)
# How a push in each body direction reads in a sentence ("pushed 0.2 m backward").
_PUSH_WORDS = {
    "ahead": "forward",
    "behind": "backward",
    "left": "to its left",
    "right": "to its right",
}


def compass(direction_xy: NDArray[np.float64]) -> str:
    """8-way compass word of a world-frame ENU direction."""
    angle = np.degrees(np.arctan2(direction_xy[1], direction_xy[0])) % 360.0
    return _COMPASS[int(((angle + 22.5) % 360.0) // 45.0)]


def body_direction(direction_xy: NDArray[np.float64], heading_rad: float) -> str:
    """8-way direction of a world vector relative to a heading ("left", "ahead-right")."""
    rel = np.degrees(np.arctan2(direction_xy[1], direction_xy[0]) - heading_rad) % 360.0
    return _BODY[int(((rel + 22.5) % 360.0) // 45.0)]


@dataclass(frozen=True)
class Narration:
    """The narrative text and the facts it was written from."""

    text: str
    facts: dict[str, Any]


def narrate(
    event: AdversityEvent,
    signal_kind: str,
    *,
    robot: str = "quadrotor",
    heading_rad: float | None = None,
    yaw_rate_radps: float | None = None,
    baseline_nu: float | None = None,
    plan_progress_m: float | None = None,
) -> Narration:
    """Narrate one event.

    signal_kind: a registered :class:`~dfm2.reasoning.signal_kinds.SignalKind` —
    "tracking_error" (a push: uses the event's x_obs / x_ref samples) or
    "cov_trace" (an estimation-quality signal); heading_rad: robot heading at
    onset (else taken from the plan's direction of travel); yaw_rate_radps:
    turning rate at onset (for wording);
    baseline_nu: the calibration median, for "rose N×" (default: the threshold);
    plan_progress_m: how far along the plan the breach began.
    """
    kind = lookup_signal_kind(signal_kind)
    s = event.samples
    t, nu = s.t_s, s.nu
    name, unit = kind.words, kind.unit
    rate = np.diff(nu) / np.diff(t) if len(t) > 1 else np.zeros(0)
    facts: dict[str, Any] = {
        "signal_kind": signal_kind,
        "robot": robot,
        "onset_s": round(float(event.onset_s), 3),
        "offset_s": round(float(event.offset_s), 3),
        "duration_s": round(float(event.duration_s), 3),
        "peak_nu": round(float(event.peak_nu), 4),
        "mean_nu": round(float(nu.mean()), 4),
        "threshold": round(float(event.threshold), 4),
        "peak_over_threshold": round(float(event.peak_nu / event.threshold), 2),
        "time_to_peak_s": round(float(event.peak_t_s - event.onset_s), 3),
        "max_rise_rate_per_s": round(float(rate.max()), 4) if rate.size else 0.0,
        "unit": unit,
    }
    if plan_progress_m is not None:
        facts["plan_progress_m"] = round(float(plan_progress_m), 2)
    motion = _motion_facts(event, heading_rad)
    facts.update(motion)
    if kind.displaces:
        text = _tracking_text(facts, robot, name)
    else:
        base = float(baseline_nu) if baseline_nu is not None else float(event.threshold)
        facts["peak_over_baseline"] = round(float(event.peak_nu / max(base, 1e-12)), 2)
        if yaw_rate_radps is not None:
            facts["yaw_rate_radps"] = round(float(yaw_rate_radps), 3)
        text = _covariance_text(facts, robot)
    return Narration(text=text, facts=facts)


def _motion_facts(event: AdversityEvent, heading_rad: float | None) -> dict[str, Any]:
    s = event.samples
    out: dict[str, Any] = {}
    if s.x_ref is None or s.x_obs is None or len(s) < 2:
        if heading_rad is not None:
            out["heading"] = compass(np.array([np.cos(heading_rad), np.sin(heading_rad)]))
        return out
    dt = float(s.t_s[-1] - s.t_s[0])
    travel = s.x_ref[-1] - s.x_ref[0]
    speed = float(np.linalg.norm(travel[:2]) / max(dt, 1e-9))
    if heading_rad is None:
        heading_rad = float(np.arctan2(travel[1], travel[0])) if speed > 0.05 else 0.0
    deviation = s.x_obs - s.x_ref
    peak = int(np.argmax(np.linalg.norm(deviation, axis=1)))
    drift = deviation[peak]
    steps = np.diff(s.x_obs[:, :2], axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    moving = lengths > 1e-6
    angles = np.arctan2(steps[moving, 1], steps[moving, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(angles)))).sum() if angles.size > 1 else 0.0
    out.update(
        {
            "speed_mps": round(speed, 2),
            "heading": compass(np.array([np.cos(heading_rad), np.sin(heading_rad)])),
            "heading_rad": round(float(heading_rad), 3),
            "drift_m": round(float(np.linalg.norm(drift)), 3),
            "drift_horizontal_m": round(float(np.linalg.norm(drift[:2])), 3),
            "drift_vertical_m": round(float(drift[2]), 3),
            "drift_world": compass(drift[:2]) if np.linalg.norm(drift[:2]) > 1e-6 else "none",
            "drift_body": body_direction(drift[:2], heading_rad)
            if np.linalg.norm(drift[:2]) > 1e-6
            else "none",
            "drift_vector_m": [round(float(v), 3) for v in drift],
            "onset_position_m": [round(float(v), 3) for v in s.x_obs[0]],
            "path_curvature_radpm": round(float(turn / max(lengths.sum(), 1e-6)), 3),
        }
    )
    return out


def _tracking_text(f: dict[str, Any], robot: str, name: str) -> str:
    if "drift_m" in f:
        vertical = ""
        if abs(f["drift_vertical_m"]) > 0.5 * max(f["drift_horizontal_m"], 1e-6):
            vertical = (
                f" and {'lifted' if f['drift_vertical_m'] > 0 else 'dropped'} "
                f"{abs(f['drift_vertical_m']):.2f} m"
            )
        where = f" {f['plan_progress_m']:.1f} m into its plan," if "plan_progress_m" in f else ""
        push = _push_words(f["drift_body"])
        head = (
            f"While flying {f['heading']} along its plan at {f['speed_mps']:.1f} m/s,{where} "
            f"the {robot} was pushed {f['drift_horizontal_m']:.2f} m {push} "
            f"({f['drift_world']}){vertical} over {f['duration_s']:.1f} s; "
        )
    else:
        head = f"The {robot} deviated from its plan for {f['duration_s']:.1f} s; "
    return head + (
        f"{name} peaked at {f['peak_nu']:.2f} {f['unit']} ({f['peak_over_threshold']:.1f}× the "
        f"{f['threshold']:.2f} {f['unit']} threshold) {f['time_to_peak_s']:.1f} s after onset, "
        f"rising at up to {f['max_rise_rate_per_s']:.2f} {f['unit']}/s."
    )


def _push_words(body_direction: str) -> str:
    """ "left" → "to its left", "behind-right" → "backward and to its right"."""
    parts = [_PUSH_WORDS.get(p, p) for p in body_direction.split("-")]
    return " and ".join(parts)


def _covariance_text(f: dict[str, Any], robot: str) -> str:
    turning = ""
    if "yaw_rate_radps" in f and abs(f["yaw_rate_radps"]) > 0.1:
        turning = f" while turning {'left' if f['yaw_rate_radps'] > 0 else 'right'}"
    facing = f" facing {f['heading']}" if "heading" in f else ""
    return (
        f"The {robot}'s pose uncertainty rose {f['peak_over_baseline']:.1f}×{turning}{facing}: "
        f"the trace of its pose covariance peaked at {f['peak_nu']:.2f} {f['unit']} "
        f"({f['peak_over_threshold']:.1f}× the {f['threshold']:.2f} {f['unit']} threshold) "
        f"{f['time_to_peak_s']:.1f} s after onset and stayed above it for "
        f"{f['duration_s']:.1f} s — its visual odometry was losing track."
    )
