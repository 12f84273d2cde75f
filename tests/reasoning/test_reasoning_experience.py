"""Experience logs: keyframes, candidates from labelled frames, and a lossless
round trip through a directory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from reasoning_events import pushed_event

from dfm2.monitor.buffer import Frame
from dfm2.reasoning.experience import (
    build_experience,
    candidates_from_frames,
    read_experience,
    select_keyframes,
    write_experience,
)

LABELS = {1: "floor", 2: "industrial floor fan", 3: "cardboard box"}


def _frame(t_s: float) -> Frame:
    """Camera at (5, 5, 1.5) looking east; a fan 2 m ahead-left, a box 4 m ahead-right."""
    h, w, f = 60, 80, 40.0
    labels = np.ones((h, w), dtype=np.int32)
    depth = np.full((h, w), np.inf, dtype=np.float32)
    labels[20:40, 10:30], depth[20:40, 10:30] = 2, 2.0
    labels[20:40, 50:70], depth[20:40, 50:70] = 3, 4.0
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = [0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]
    T[:3, 3] = [5.0, 5.0, 1.5]
    rgb = np.full((h, w, 3), int(10 * t_s) % 255, dtype=np.uint8)
    return Frame(t_s, rgb, depth, K, T, labels)


def test_keyframes_are_pre_onset_onset_peak_offset() -> None:
    event = pushed_event()  # onset 10 s, peak 11 s, offset 12 s
    frames = [_frame(t) for t in np.arange(8.0, 13.01, 0.1)]
    roles = {k.role: k.frame.t_s for k in select_keyframes(frames, event)}
    assert roles["pre_onset"] < 10.0 <= roles["onset"] < 10.11  # first frame at or after onset
    assert roles["peak"] == pytest.approx(event.peak_t_s, abs=0.06)
    assert roles["offset"] == pytest.approx(12.0)
    assert select_keyframes([], event) == ()


def test_candidates_are_placed_from_depth_and_ranked_by_distance() -> None:
    cands = candidates_from_frames([_frame(10.0)], LABELS, np.array([5.0, 5.0, 1.5]), 0.0)
    assert [c.label for c in cands] == ["industrial floor fan", "cardboard box"]  # floor ignored
    fan, box = cands
    assert fan.position_m[0] == pytest.approx(7.0, abs=0.01) and fan.relative_m[1] > 0  # left
    assert box.position_m[0] == pytest.approx(9.0, abs=0.01) and box.relative_m[1] < 0  # right
    assert fan.distance_m < box.distance_m


def test_build_write_read_round_trip(tmp_path: Path) -> None:
    event = pushed_event()
    frames = [_frame(t) for t in np.arange(9.0, 12.6, 0.1)]
    exp = build_experience(event, "tracking_error", frames, LABELS, event_id="ev-1")
    assert exp.candidates and "pushed" in exp.narrative
    write_experience(exp, tmp_path / "ev-1")
    back = read_experience(tmp_path / "ev-1")
    assert back.narrative == exp.narrative and back.facts == exp.facts
    assert back.candidates == exp.candidates
    assert [k.role for k in back.keyframes] == [k.role for k in exp.keyframes]
    for a, b in zip(exp.keyframes, back.keyframes, strict=True):
        np.testing.assert_array_equal(a.frame.rgb, b.frame.rgb)
        np.testing.assert_array_equal(a.frame.depth_m, b.frame.depth_m)
        np.testing.assert_array_equal(a.frame.labels, b.frame.labels)
    np.testing.assert_array_equal(back.drift_direction_world, exp.drift_direction_world)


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
