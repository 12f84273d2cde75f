"""Build, write and read experience logs: the multimodal record of one event.

An experience is written to a directory so that any reasoner can be replayed on it
later::

    DIR/experience.json   narrative, facts, candidates, keyframe metadata
    DIR/<role>.png        keyframe RGB (pre_onset, onset, peak, offset)
    DIR/<role>.npz        depth, labels, K, T_world_cam of that keyframe
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.monitor.buffer import Frame
from dfm2.monitor.events import AdversityEvent
from dfm2.perception.backprojection import backproject
from dfm2.reasoning.base import Candidate, Experience, Keyframe
from dfm2.reasoning.narration import narrate

EXPERIENCE_SCHEMA_VERSION = 1
KEYFRAME_ROLES = ("pre_onset", "onset", "peak", "offset")


def select_keyframes(frames: Sequence[Frame], event: AdversityEvent) -> tuple[Keyframe, ...]:
    """Pick the last frame before onset, the first at or after onset and the frames
    nearest the peak and the offset (duplicates dropped, time order kept)."""
    if not frames:
        return ()
    t = np.array([f.t_s for f in frames])
    before = np.flatnonzero(t < event.onset_s)
    after = np.flatnonzero(t >= event.onset_s)
    picks = {
        "pre_onset": int(before[-1]) if before.size else None,
        "onset": int(after[0]) if after.size else int(np.argmin(np.abs(t - event.onset_s))),
        "peak": int(np.argmin(np.abs(t - event.peak_t_s))),
        "offset": int(np.argmin(np.abs(t - event.offset_s))),
    }
    out, used = [], set()
    for role in KEYFRAME_ROLES:
        i = picks[role]
        if i is not None and i not in used:
            used.add(i)
            out.append(Keyframe(role, frames[i]))
    return tuple(out)


def candidates_from_frames(
    frames: Sequence[Frame],
    label_names: Mapping[int, str],
    onset_position_m: NDArray[np.float64],
    heading_rad: float,
    *,
    max_distance_m: float = 10.0,
    min_pixels: int = 20,
    ignore_labels: Sequence[str] = ("floor",),
) -> tuple[Candidate, ...]:
    """Objects seen in ``frames`` (per-pixel instance ids → labels), each placed at
    the centroid of its back-projected pixels, nearest first."""
    sums: dict[int, NDArray[np.float64]] = {}
    counts: dict[int, int] = {}
    for f in frames:
        if f.labels is None:
            continue
        bp = backproject(f.depth_m, f.K, f.T_world_cam, mask=f.labels > 0)
        ids = f.labels[bp.pixel_rc[:, 0], bp.pixel_rc[:, 1]]
        uniq, inv = np.unique(ids, return_inverse=True)
        total = np.zeros((len(uniq), 3))
        np.add.at(total, inv, bp.points_world)
        n = np.bincount(inv, minlength=len(uniq))
        for inst, s, c in zip(uniq.tolist(), total, n.tolist(), strict=True):
            sums[inst] = sums.get(inst, 0.0) + s
            counts[inst] = counts.get(inst, 0) + c
    onset = np.asarray(onset_position_m, dtype=float)
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    out = []
    for inst, total in sums.items():
        label = label_names.get(inst)
        if label is None or label in ignore_labels or counts[inst] < min_pixels:
            continue
        centre = total / counts[inst]
        d = centre - onset
        dist = float(np.linalg.norm(d))
        if dist > max_distance_m:
            continue
        rel = (c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
        out.append(
            Candidate(
                label,
                tuple(float(v) for v in centre),
                tuple(float(v) for v in rel),
                dist,
                int(inst),
            )
        )
    return tuple(sorted(out, key=lambda cand: cand.distance_m))


def build_experience(
    event: AdversityEvent,
    signal_kind: str,
    frames: Sequence[Frame],
    label_names: Mapping[int, str] | None = None,
    *,
    event_id: str = "event",
    robot: str = "quadrotor",
    heading_rad: float | None = None,
    candidates: Sequence[Candidate] | None = None,
    **narrate_options: Any,
) -> Experience:
    """Narrate an event, pick keyframes and (unless given) gather candidates."""
    narration = narrate(event, signal_kind, robot=robot, heading_rad=heading_rad, **narrate_options)
    facts = narration.facts
    keyframes = select_keyframes(frames, event)
    s = event.samples
    onset = s.x_obs[0] if s.x_obs is not None else None
    if onset is None and keyframes:
        onset = keyframes[0].frame.T_world_cam[:3, 3]
    drift = np.asarray(facts["drift_vector_m"]) if "drift_vector_m" in facts else None
    heading = heading_rad if heading_rad is not None else facts.get("heading_rad", 0.0)
    if candidates is None:
        candidates = (
            candidates_from_frames([k.frame for k in keyframes], label_names, onset, heading)
            if label_names is not None and onset is not None
            else ()
        )
    return Experience(
        event_id=event_id,
        signal_kind=signal_kind,
        narrative=narration.text,
        facts=facts,
        keyframes=keyframes,
        candidates=tuple(candidates),
        robot=robot,
        onset_position_m=None if onset is None else np.asarray(onset, dtype=float),
        drift_direction_world=drift,
    )


def write_experience(experience: Experience, directory: str | Path) -> Path:
    """Write ``experience`` to ``directory`` (created); returns the JSON path."""
    from PIL import Image

    root = Path(directory)
    root.mkdir(parents=True, exist_ok=True)
    keyframes = []
    for k in experience.keyframes:
        f = k.frame
        Image.fromarray(np.asarray(f.rgb)).save(root / f"{k.role}.png")
        arrays = {"depth_m": f.depth_m, "K": f.K, "T_world_cam": f.T_world_cam}
        if f.labels is not None:
            arrays["labels"] = f.labels
        np.savez_compressed(root / f"{k.role}.npz", **arrays)
        keyframes.append(
            {"role": k.role, "t_s": f.t_s, "png": f"{k.role}.png", "arrays": f"{k.role}.npz"}
        )
    doc = {
        "schema_version": EXPERIENCE_SCHEMA_VERSION,
        "event_id": experience.event_id,
        "signal_kind": experience.signal_kind,
        "robot": experience.robot,
        "narrative": experience.narrative,
        "facts": experience.facts,
        "candidates": [c.__dict__ for c in experience.candidates],
        "keyframes": keyframes,
        "onset_position_m": None
        if experience.onset_position_m is None
        else [float(v) for v in experience.onset_position_m],
        "drift_direction_world": None
        if experience.drift_direction_world is None
        else [float(v) for v in experience.drift_direction_world],
    }
    path = root / "experience.json"
    path.write_text(json.dumps(doc, indent=2))
    return path


def read_experience(directory: str | Path) -> Experience:
    """Inverse of :func:`write_experience`; errors name the file and the key."""
    from PIL import Image

    root = Path(directory)
    path = root / "experience.json"
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"experience: {path} not found") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"experience: {path} is not valid JSON ({exc})") from None
    try:
        keyframes = []
        for k in doc["keyframes"]:
            rgb = np.asarray(Image.open(root / k["png"]).convert("RGB"))
            arr = np.load(root / k["arrays"])
            frame = Frame(
                float(k["t_s"]),
                rgb,
                arr["depth_m"],
                arr["K"],
                arr["T_world_cam"],
                arr.get("labels", None),
            )
            keyframes.append(Keyframe(k["role"], frame))
        cands = tuple(
            Candidate(
                c["label"],
                tuple(c["position_m"]),
                tuple(c["relative_m"]),
                float(c["distance_m"]),
                c.get("instance_id"),
            )
            for c in doc["candidates"]
        )
        onset, drift = doc.get("onset_position_m"), doc.get("drift_direction_world")
        return Experience(
            event_id=doc["event_id"],
            signal_kind=doc["signal_kind"],
            narrative=doc["narrative"],
            facts=doc["facts"],
            keyframes=tuple(keyframes),
            candidates=cands,
            robot=doc.get("robot", "quadrotor"),
            onset_position_m=None if onset is None else np.asarray(onset, dtype=float),
            drift_direction_world=None if drift is None else np.asarray(drift, dtype=float),
        )
    except KeyError as exc:
        raise ValueError(f"experience: {path} is missing key {exc}") from None
