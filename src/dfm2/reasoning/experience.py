"""Build, write and read experience logs: the multimodal record of one event.

An experience is written to a directory so that any reasoner can be replayed on it
later::

    DIR/experience.json   narrative, facts, candidates, keyframe metadata
    DIR/<role>.png        keyframe RGB (pre_onset, onset, peak, offset)
    DIR/<role>.npz        depth, K, T_world_cam of that keyframe
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2._parse import loads_json
from dfm2.monitor.buffer import Frame
from dfm2.monitor.events import AdversityEvent
from dfm2.perception.backprojection import backproject
from dfm2.perception.base import DenseFeatures
from dfm2.perception.objects import DetectedObject, ObjectDetector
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


@dataclass
class _Track:
    """Detections of one object over several views: pixel-weighted position sums and
    name votes (confidence × pixels)."""

    sum_m: NDArray[np.float64]
    pixels: int
    votes: dict[str, float]
    frames: set[int]
    feature_sum: NDArray[np.float64] | None = None  # pixel-weighted, over views

    @property
    def centre_m(self) -> NDArray[np.float64]:
        return self.sum_m / self.pixels


def _fuse(
    views: Sequence[tuple[int, DetectedObject, NDArray[np.float64], int, Any]], radius_m: float
) -> list[_Track]:
    """Greedy multi-view association, largest detections first: a detection joins the
    nearest track within ``radius_m`` that has none from its frame, else starts one."""
    tracks: list[_Track] = []
    for frame_index, det, total, n, feature in sorted(views, key=lambda v: -v[3]):
        centre = total / n
        near = [
            (float(np.linalg.norm(tr.centre_m - centre)), i)
            for i, tr in enumerate(tracks)
            if frame_index not in tr.frames
        ]
        near = [(d, i) for d, i in near if d <= radius_m]
        if near:
            tr = tracks[min(near)[1]]
            tr.sum_m, tr.pixels = tr.sum_m + total, tr.pixels + n
            tr.frames.add(frame_index)
        else:
            tr = _Track(total.copy(), n, {}, {frame_index})
            tracks.append(tr)
        tr.votes[det.name] = tr.votes.get(det.name, 0.0) + float(det.confidence) * n
        if feature is not None:
            add = n * np.asarray(feature, dtype=np.float64)
            tr.feature_sum = add if tr.feature_sum is None else tr.feature_sum + add
    return tracks


def mask_feature(features: DenseFeatures, mask: NDArray[np.bool_]) -> NDArray[np.float64] | None:
    """(D,) mean feature of the cells under ``mask`` (H, W), each cell weighted by its
    masked pixels; None for an empty mask or a mask of another image size."""
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != tuple(features.image_shape) or not mask.any():
        return None
    h, w, D = features.features.shape
    s = int(features.stride_px)
    rows, cols = np.nonzero(mask)
    cells = np.bincount((rows // s) * w + cols // s, minlength=h * w)
    return cells @ features.features.reshape(h * w, D).astype(np.float64) / len(rows)


def candidates_from_detections(
    frames: Sequence[Frame],
    detections: Sequence[Sequence[DetectedObject]],
    onset_position_m: NDArray[np.float64],
    heading_rad: float,
    *,
    max_distance_m: float = 10.0,
    min_pixels: int = 20,
    fuse_radius_m: float = 0.75,
    ignore_labels: Sequence[str] = ("floor",),
    features: Sequence[DenseFeatures | None] | None = None,
    cause_texts: NDArray[np.float32] | None = None,
) -> tuple[Candidate, ...]:
    """The objects perception found in ``frames`` (``detections[i]`` for ``frames[i]``),
    fused over views, nearest the onset first.

    Each detection is placed at the centroid of its back-projected pixels (valid
    depth only); detections of different frames whose centroids lie within
    ``fuse_radius_m`` are one object, named by the confidence × pixel vote of its
    views (a fan seen once as "air conditioner" and twice as "floor fan" is a floor
    fan). Objects with fewer than ``min_pixels`` pixels over all views, farther than
    ``max_distance_m`` from the onset or named in ``ignore_labels`` are dropped.

    With ``features`` (frame i's dense features, or None) each candidate's
    ``appearance`` is its pixel-weighted mean feature over its views (normalised);
    with ``cause_texts`` (P, D) as well (unit text embeddings, in the same space, of
    what causes the event's signal) its ``looks_like_cause`` is the largest cosine
    between that feature and those texts.
    """
    if len(detections) != len(frames):
        raise ValueError(
            f"detections: expected one list per frame ({len(frames)}), got {len(detections)}"
        )
    feats = list(features) if features is not None else [None] * len(frames)
    if len(feats) != len(frames):
        raise ValueError(f"features: expected one per frame ({len(frames)}), got {len(feats)}")
    views = []
    for i, (f, dets, fx) in enumerate(zip(frames, detections, feats, strict=True)):
        for det in dets:
            if det.name in ignore_labels:
                continue
            mask = np.asarray(det.mask, bool)
            bp = backproject(f.depth_m, f.K, f.T_world_cam, mask=mask)
            if len(bp.points_world):
                feature = None if fx is None else mask_feature(fx, mask)
                views.append((i, det, bp.points_world.sum(axis=0), len(bp.points_world), feature))
    onset = np.asarray(onset_position_m, dtype=float)
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    out = []
    for tr in _fuse(views, fuse_radius_m):
        if tr.pixels < min_pixels:
            continue
        centre = tr.centre_m
        d = centre - onset
        dist = float(np.linalg.norm(d))
        if dist > max_distance_m:
            continue
        label = max(tr.votes, key=lambda name: (tr.votes[name], name))
        rel = (c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
        looks, appearance = None, None
        if tr.feature_sum is not None:
            v = tr.feature_sum / max(float(np.linalg.norm(tr.feature_sum)), 1e-12)
            appearance = tuple(float(x) for x in v)
            if cause_texts is not None:
                looks = float(np.max(np.asarray(cause_texts, dtype=np.float64) @ v))
        out.append(
            Candidate(
                label,
                tuple(float(v) for v in centre),
                tuple(float(v) for v in rel),
                dist,
                views=len(tr.frames),
                looks_like_cause=looks,
                appearance=appearance,
            )
        )
    return tuple(sorted(out, key=lambda cand: cand.distance_m))


def detected_candidates(
    frames: Sequence[Frame],
    detector: ObjectDetector,
    onset_position_m: NDArray[np.float64],
    heading_rad: float,
    features: Sequence[DenseFeatures | None] | None = None,
    **options: Any,
) -> tuple[Candidate, ...]:
    """:func:`candidates_from_detections` with ``detector`` run on every frame
    (``features[i]``: frame i's dense features if already computed; with
    ``cause_texts`` among the options they also give each candidate's look)."""
    feats = list(features) if features is not None else [None] * len(frames)
    dets = [detector.detect(f, x) for f, x in zip(frames, feats, strict=True)]
    return candidates_from_detections(
        frames, dets, onset_position_m, heading_rad, features=feats, **options
    )


def build_experience(
    event: AdversityEvent,
    signal_kind: str,
    frames: Sequence[Frame],
    detector: ObjectDetector | None = None,
    *,
    event_id: str = "event",
    robot: str = "quadrotor",
    heading_rad: float | None = None,
    candidates: Sequence[Candidate] | None = None,
    **narrate_options: Any,
) -> Experience:
    """Narrate an event, pick keyframes and (unless given) gather candidates: the
    objects ``detector`` finds in the keyframes (none without a detector)."""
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
            detected_candidates([k.frame for k in keyframes], detector, onset, heading)
            if detector is not None and onset is not None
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
        doc = loads_json(path.read_text())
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
            )
            keyframes.append(Keyframe(k["role"], frame))
        cands = tuple(
            Candidate(
                c["label"],
                tuple(c["position_m"]),
                tuple(c["relative_m"]),
                float(c["distance_m"]),
                int(c.get("views", 1)),
                None if c.get("looks_like_cause") is None else float(c["looks_like_cause"]),
                None if c.get("appearance") is None else tuple(float(v) for v in c["appearance"]),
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
