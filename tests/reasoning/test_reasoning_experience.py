"""Experience logs: keyframes, candidates from what perception detected (fused over
views), and a lossless round trip through a directory."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from reasoning_events import pushed_event

from dfm2.monitor.buffer import Frame
from dfm2.perception.base import DenseFeatures
from dfm2.perception.objects import DetectedObject, ObjectDetector
from dfm2.reasoning.base import Candidate
from dfm2.reasoning.experience import (
    build_experience,
    candidates_from_detections,
    detected_candidates,
    mask_feature,
    read_experience,
    select_keyframes,
    write_experience,
)

H, W, F = 60, 80, 100.0
K = np.array([[F, 0.0, W / 2], [0.0, F, H / 2], [0.0, 0.0, 1.0]])
ONSET = np.array([5.0, 5.0, 1.5])

Region = tuple[slice, slice]
FAN: Region = (slice(20, 40), slice(10, 30))  # 400 px, left of the image centre
BOX: Region = (slice(20, 40), slice(50, 70))  # 400 px, right of the image centre
FLOOR: Region = (slice(45, 60), slice(0, W))  # the bottom rows
SMALL_FAN: Region = (slice(25, 35), slice(15, 25))  # 100 px inside FAN
TINY: Region = (slice(28, 31), slice(18, 22))  # 12 px inside FAN
SCENE = ((FAN, 2.0), (BOX, 4.0), (FLOOR, 3.0))


def _pose(x_m: float = 5.0) -> np.ndarray:
    """Camera at (x_m, 5, 1.5) looking east (OpenCV RDF camera, ENU world)."""
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = [0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]
    T[:3, 3] = [x_m, 5.0, 1.5]
    return T


def _frame(t_s: float, x_m: float = 5.0, regions=SCENE) -> Frame:
    """A wall 10 m ahead, with the given (region, depth) patches in front of it."""
    depth = np.full((H, W), 10.0, dtype=np.float32)
    for region, d in regions:
        depth[region] = d
    rgb = np.full((H, W, 3), int(10 * t_s) % 255, dtype=np.uint8)
    return Frame(t_s, rgb, depth, K.copy(), _pose(x_m))


def _mask(region: Region) -> np.ndarray:
    m = np.zeros((H, W), dtype=bool)
    m[region] = True
    return m


def _det(name: str, region: Region, confidence: float = 0.9) -> DetectedObject:
    return DetectedObject(name, _mask(region), confidence)


def _centroid(frame: Frame, region: Region) -> np.ndarray:
    """World centroid of a region's pixels, by the pinhole model written out."""
    v, u = np.nonzero(_mask(region))
    d = frame.depth_m[v, u].astype(float)
    cam = np.stack([(u - K[0, 2]) / F * d, (v - K[1, 2]) / F * d, d])
    return (frame.T_world_cam[:3, :3] @ cam).T.mean(axis=0) + frame.T_world_cam[:3, 3]


SCENE_DETECTIONS = [
    _det("floor", FLOOR),
    _det("industrial floor fan", FAN),
    _det("cardboard box", BOX),
]


class _FixedDetector(ObjectDetector):
    """Reports the same detections in every frame and records what it was given."""

    def __init__(self, detections: list[DetectedObject]) -> None:
        self.detections = detections
        self.calls: list[tuple[float, object]] = []

    def detect(self, frame, features=None):
        self.calls.append((frame.t_s, features))
        return list(self.detections)


def test_keyframes_are_pre_onset_onset_peak_offset() -> None:
    event = pushed_event()  # onset 10 s, peak 11 s, offset 12 s
    frames = [_frame(t) for t in np.arange(8.0, 13.01, 0.1)]
    roles = {k.role: k.frame.t_s for k in select_keyframes(frames, event)}
    assert roles["pre_onset"] < 10.0 <= roles["onset"] < 10.11  # first frame at or after onset
    assert roles["peak"] == pytest.approx(event.peak_t_s, abs=0.06)
    assert roles["offset"] == pytest.approx(12.0)
    assert select_keyframes([], event) == ()


def test_candidates_are_placed_from_depth_and_ranked_by_distance() -> None:
    frame = _frame(10.0)
    cands = candidates_from_detections([frame], [SCENE_DETECTIONS], ONSET, 0.0)
    assert [c.label for c in cands] == ["industrial floor fan", "cardboard box"]  # floor ignored
    fan, box = cands
    assert fan.position_m[0] == pytest.approx(7.0, abs=0.01) and fan.relative_m[1] > 0  # left
    assert box.position_m[0] == pytest.approx(9.0, abs=0.01) and box.relative_m[1] < 0  # right
    np.testing.assert_allclose(fan.position_m, _centroid(frame, FAN), atol=1e-5)
    np.testing.assert_allclose(box.position_m, _centroid(frame, BOX), atol=1e-5)
    assert fan.distance_m == pytest.approx(np.linalg.norm(_centroid(frame, FAN) - ONSET))
    assert fan.distance_m < box.distance_m
    assert fan.views == box.views == 1
    # relative_m is in the body frame at onset: facing west, both are behind, sides swap
    back = candidates_from_detections([frame], [SCENE_DETECTIONS], ONSET, np.pi)
    assert back[0].relative_m[0] < 0 and back[0].relative_m[1] < 0
    np.testing.assert_allclose(back[0].relative_m[:2], -np.array(fan.relative_m[:2]), atol=1e-9)


@pytest.mark.parametrize(
    ("conf_seen_once", "conf_seen_large", "winner"),
    [(0.9, 0.5, "floor fan"), (0.9, 0.2, "air conditioner")],
)
def test_one_object_seen_in_two_frames_under_two_names_is_one_candidate(
    conf_seen_once: float, conf_seen_large: float, winner: str
) -> None:
    """Views 0.5 m apart along the way; the name is the confidence × pixels vote
    (100 px × 0.9 = 90 against 400 px × 0.5 = 200, or × 0.2 = 80)."""
    a = _frame(10.0, x_m=5.0, regions=((FAN, 2.0),))
    b = _frame(10.1, x_m=5.5, regions=((FAN, 1.5),))  # same fan, 0.5 m closer
    dets = [
        [_det("air conditioner", SMALL_FAN, conf_seen_once)],
        [_det("floor fan", FAN, conf_seen_large)],
    ]
    (cand,) = candidates_from_detections([a, b], dets, ONSET, 0.0)
    assert cand.label == winner and cand.views == 2
    expected = (100 * _centroid(a, SMALL_FAN) + 400 * _centroid(b, FAN)) / 500
    np.testing.assert_allclose(cand.position_m, expected, atol=1e-5)  # pixel-weighted
    assert cand.position_m[0] == pytest.approx(7.0, abs=0.01)


def _features(looks: list[tuple[Region, np.ndarray]], stride: int = 2) -> DenseFeatures:
    """Dense features (stride 2) of a 60 × 80 image: e0 everywhere, ``looks`` per region
    (the regions are cell-aligned)."""
    grid = np.zeros((H // stride, W // stride, 3), dtype=np.float32)
    grid[..., 0] = 1.0
    for (rows, cols), v in looks:
        grid[
            rows.start // stride : rows.stop // stride, cols.start // stride : cols.stop // stride
        ] = v
    return DenseFeatures(grid, stride, (H, W))


def test_mask_feature_is_the_pixel_weighted_mean_of_the_cells_under_the_mask() -> None:
    feats = _features([(FAN, np.array([0.0, 1.0, 0.0]))])
    np.testing.assert_allclose(mask_feature(feats, _mask(FAN)), [0.0, 1.0, 0.0])
    half = _mask((slice(20, 40), slice(20, 40)))  # 200 px on the fan, 200 px beside it
    np.testing.assert_allclose(mask_feature(feats, half), [0.5, 0.5, 0.0])
    assert mask_feature(feats, np.zeros((H, W), bool)) is None
    assert mask_feature(feats, np.ones((H // 2, W), bool)) is None  # another image size


def test_candidates_get_their_look_from_the_features_of_their_views() -> None:
    blows = np.array([0.0, 1.0, 0.0], dtype=np.float32)  # "what blows air", unit
    a, b = (
        _frame(10.0, x_m=5.0, regions=((FAN, 2.0),)),
        _frame(10.1, x_m=5.5, regions=((FAN, 1.5),)),
    )
    tilted = np.array([0.6, 0.8, 0.0], dtype=np.float32)
    feats = [_features([(FAN, blows)]), _features([(FAN, tilted)])]
    dets = [[_det("air circulator", FAN)], [_det("air circulator", FAN)]]
    texts = np.stack([blows, np.array([0.0, 0.0, 1.0], np.float32)])
    (cand,) = candidates_from_detections(
        [a, b], dets, ONSET, 0.0, features=feats, cause_texts=texts
    )
    mean = (blows + tilted) / np.linalg.norm(blows + tilted)  # equal pixels in both views
    assert cand.looks_like_cause == pytest.approx(float(mean @ blows))
    # without texts, or without features, there is no look
    (plain,) = candidates_from_detections([a, b], dets, ONSET, 0.0, features=feats)
    assert plain.looks_like_cause is None
    (blind,) = candidates_from_detections([a, b], dets, ONSET, 0.0, cause_texts=texts)
    assert blind.looks_like_cause is None
    with pytest.raises(ValueError, match=r"features: expected one per frame \(2\), got 1"):
        candidates_from_detections([a, b], dets, ONSET, 0.0, features=feats[:1], cause_texts=texts)


def test_objects_far_apart_stay_apart_and_one_frame_never_fuses_with_itself() -> None:
    near = _frame(10.0, regions=((FAN, 2.0),))
    far = _frame(10.1, regions=((FAN, 4.0),))  # same pixels, same name, 2 m farther
    cands = candidates_from_detections(
        [near, far], [[_det("floor fan", FAN)], [_det("floor fan", FAN)]], ONSET, 0.0
    )
    assert [c.label for c in cands] == ["floor fan", "floor fan"]
    assert [c.views for c in cands] == [1, 1]
    assert cands[0].position_m[0] == pytest.approx(7.0, abs=0.01)
    assert cands[1].position_m[0] == pytest.approx(9.0, abs=0.01)
    # two detections of one frame are two objects, however close
    left, right = (slice(20, 40), slice(10, 20)), (slice(20, 40), slice(20, 30))
    cands = candidates_from_detections(
        [near], [[_det("floor fan", left), _det("floor fan", right)]], ONSET, 0.0
    )
    assert len(cands) == 2 and all(c.views == 1 for c in cands)


def test_ignored_labels_are_dropped() -> None:
    frame = _frame(10.0)
    labels = [c.label for c in candidates_from_detections([frame], [SCENE_DETECTIONS], ONSET, 0.0)]
    assert "floor" not in labels
    everything = candidates_from_detections(
        [frame], [SCENE_DETECTIONS], ONSET, 0.0, ignore_labels=()
    )
    assert {c.label for c in everything} == {"floor", "industrial floor fan", "cardboard box"}
    no_box = candidates_from_detections(
        [frame], [SCENE_DETECTIONS], ONSET, 0.0, ignore_labels=("cardboard box",)
    )
    assert {c.label for c in no_box} == {"floor", "industrial floor fan"}


def test_min_pixels_counts_valid_pixels_over_all_views() -> None:
    frame = _frame(10.0)
    tiny = [[_det("screw", TINY)]]  # 12 px
    assert candidates_from_detections([frame], tiny, ONSET, 0.0) == ()  # default 20
    (kept,) = candidates_from_detections([frame], tiny, ONSET, 0.0, min_pixels=12)
    assert kept.label == "screw"
    # seen twice: 24 px over two views reach the bound that neither view does alone
    (twice,) = candidates_from_detections([frame, _frame(10.1)], tiny * 2, ONSET, 0.0)
    assert twice.views == 2
    # pixels without a depth return (NaN, +inf, 0) place nothing and count for nothing
    holes = _frame(10.2)
    holes.depth_m[FAN] = np.inf
    holes.depth_m[20:25, 10:30] = np.nan
    holes.depth_m[25:30, 10:30] = 0.0
    holes.depth_m[39, 10:30] = 2.0  # 20 valid pixels left in the fan's 400
    dets = [[_det("floor fan", FAN)]]
    (fan,) = candidates_from_detections([holes], dets, ONSET, 0.0, min_pixels=20)
    assert fan.position_m[0] == pytest.approx(7.0, abs=0.01)
    assert candidates_from_detections([holes], dets, ONSET, 0.0, min_pixels=21) == ()
    holes.depth_m[39, 10:30] = np.inf
    assert candidates_from_detections([holes], dets, ONSET, 0.0, min_pixels=0) == ()


def test_max_distance_drops_far_objects() -> None:
    frame = _frame(10.0)
    cands = candidates_from_detections([frame], [SCENE_DETECTIONS], ONSET, 0.0, max_distance_m=3.0)
    assert [c.label for c in cands] == ["industrial floor fan"]
    assert all(c.distance_m <= 3.0 for c in cands)
    far_onset = ONSET + np.array([-20.0, 0.0, 0.0])  # everything beyond the default 10 m
    assert candidates_from_detections([frame], [SCENE_DETECTIONS], far_onset, 0.0) == ()


def test_detections_must_match_the_frames() -> None:
    frames = [_frame(10.0), _frame(10.1)]
    with pytest.raises(ValueError, match=r"^detections: expected one list per frame \(2\), got 1"):
        candidates_from_detections(frames, [SCENE_DETECTIONS], ONSET, 0.0)
    assert candidates_from_detections([], [], ONSET, 0.0) == ()
    assert candidates_from_detections(frames, [[], []], ONSET, 0.0) == ()


def test_detected_candidates_runs_the_detector_on_every_frame() -> None:
    frames = [_frame(10.0), _frame(10.1)]
    detector = _FixedDetector(SCENE_DETECTIONS)
    got = detected_candidates(frames, detector, ONSET, 0.0)
    assert detector.calls == [(10.0, None), (10.1, None)]
    expected = candidates_from_detections(frames, [SCENE_DETECTIONS] * 2, ONSET, 0.0)
    assert got == expected and all(c.views == 2 for c in got)
    feats = [_features([(FAN, np.array([0.0, 1.0, 0.0]))]) for _ in frames]
    near = detected_candidates(frames, detector, ONSET, 0.0, features=feats, max_distance_m=3.0)
    assert [x for _, x in detector.calls[2:]] == feats  # handed through as given
    assert [c.label for c in near] == ["industrial floor fan"]
    assert near[0].appearance == (0.0, 1.0, 0.0) and near[0].looks_like_cause is None
    with pytest.raises(ValueError):
        detected_candidates(frames, detector, ONSET, 0.0, features=feats[:1])


def test_build_write_read_round_trip(tmp_path: Path) -> None:
    event = pushed_event()
    frames = [_frame(t) for t in np.arange(9.0, 12.6, 0.1)]
    detector = _FixedDetector(SCENE_DETECTIONS)
    exp = build_experience(event, "tracking_error", frames, detector, event_id="ev-1")
    assert exp.candidates and "pushed" in exp.narrative
    # the detector ran on the keyframes, whose views of each object fuse
    assert [t for t, _ in detector.calls] == [k.frame.t_s for k in exp.keyframes]
    assert [c.label for c in exp.candidates] == ["industrial floor fan", "cardboard box"]
    assert all(c.views == len(exp.keyframes) == 4 for c in exp.candidates)
    looked = replace(exp.candidates[0], looks_like_cause=0.61)
    exp = replace(exp, candidates=(looked, *exp.candidates[1:]))
    write_experience(exp, tmp_path / "ev-1")
    back = read_experience(tmp_path / "ev-1")
    assert back.narrative == exp.narrative and back.facts == exp.facts
    assert back.candidates == exp.candidates and back.candidates[0].looks_like_cause == 0.61
    assert [k.role for k in back.keyframes] == [k.role for k in exp.keyframes]
    for a, b in zip(exp.keyframes, back.keyframes, strict=True):
        assert a.frame.t_s == b.frame.t_s
        np.testing.assert_array_equal(a.frame.rgb, b.frame.rgb)
        np.testing.assert_array_equal(a.frame.depth_m, b.frame.depth_m)
        np.testing.assert_array_equal(a.frame.K, b.frame.K)
        np.testing.assert_array_equal(a.frame.T_world_cam, b.frame.T_world_cam)
    np.testing.assert_array_equal(back.drift_direction_world, exp.drift_direction_world)
    np.testing.assert_array_equal(back.onset_position_m, exp.onset_position_m)
    # a log holds what the robot had: no instance ids anywhere
    doc = json.loads((tmp_path / "ev-1" / "experience.json").read_text())
    assert "labels" not in json.dumps(doc["keyframes"])
    assert all(set(c) >= {"label", "views"} and "instance_id" not in c for c in doc["candidates"])
    for k in doc["keyframes"]:
        with np.load(tmp_path / "ev-1" / k["arrays"]) as arrays:
            assert set(arrays.files) == {"depth_m", "K", "T_world_cam"}


def test_a_log_without_views_reads_as_seen_once(tmp_path: Path) -> None:
    cand = Candidate("floor fan", (7.0, 5.4, 1.5), (2.0, 0.4, 0.0), 2.04, views=3)
    exp = build_experience(pushed_event(), "tracking_error", [_frame(10.0)], candidates=[cand])
    path = write_experience(exp, tmp_path / "ev")
    assert read_experience(tmp_path / "ev").candidates == (cand,)
    doc = json.loads(path.read_text())
    del doc["candidates"][0]["views"]
    path.write_text(json.dumps(doc))
    (old,) = read_experience(tmp_path / "ev").candidates
    assert old.views == 1 and old.label == "floor fan"


def test_without_a_detector_there_are_no_candidates() -> None:
    frames = [_frame(t) for t in np.arange(9.0, 12.6, 0.1)]
    exp = build_experience(pushed_event(), "tracking_error", frames)
    assert exp.candidates == () and len(exp.keyframes) == 4


def test_reading_a_broken_log_names_the_problem(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="experience:"):
        read_experience(tmp_path / "missing")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "experience.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_experience(tmp_path / "bad")
    (tmp_path / "bad" / "experience.json").write_text('{"keyframes": []}')
    with pytest.raises(ValueError, match="missing key"):
        read_experience(tmp_path / "bad")
