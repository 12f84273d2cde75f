"""Narration: facts computed from an event and the wording built from them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from reasoning_events import covariance_event, pushed_event

from dfm2.reasoning.narration import body_direction, compass, narrate


def test_push_to_the_left_while_flying_east() -> None:
    n = narrate(pushed_event(push_dir=(0.0, 1.0)), "tracking_error", plan_progress_m=12.0)
    f = n.facts
    assert f["heading"] == "east" and f["speed_mps"] == pytest.approx(1.5, abs=0.01)
    assert f["drift_body"] == "left" and f["drift_world"] == "north"
    assert f["drift_m"] == pytest.approx(0.6, abs=0.01)
    assert f["peak_over_threshold"] == pytest.approx(0.65 / 0.15, rel=0.02)
    assert f["duration_s"] == pytest.approx(2.0)
    assert "flying east" in n.text and "0.60 m to its left (north)" in n.text
    assert "12.0 m into its plan" in n.text
    json.dumps(f)  # the facts are JSON-able


def test_push_to_the_right_and_compass_words() -> None:
    f = narrate(pushed_event(push_dir=(0.0, -1.0)), "tracking_error").facts
    assert f["drift_body"] == "right" and f["drift_world"] == "south"
    assert compass(np.array([1.0, 1.0])) == "north-east"
    assert body_direction(np.array([-1.0, 0.0]), heading_rad=np.pi / 2) == "left"


@pytest.mark.parametrize(
    ("push_dir", "words"),
    [((-1.0, 0.0), "m backward (west)"), ((1.0, 1.0), "m forward and to its left (north-east)")],
)
def test_pushes_along_the_heading_read_as_forward_or_backward(push_dir, words) -> None:
    text = narrate(pushed_event(push_dir=push_dir), "tracking_error").text
    assert words in text and "to its behind" not in text and "to its ahead" not in text


def test_covariance_events_get_their_own_wording() -> None:
    n = narrate(
        covariance_event(),
        "cov_trace",
        heading_rad=np.pi / 4,
        yaw_rate_radps=0.5,
        baseline_nu=0.5,
        robot="wheeled robot",
    )
    assert n.facts["peak_over_baseline"] == pytest.approx(2.5 / 0.5, rel=0.01)
    assert "pose uncertainty rose 5.0× while turning left facing north-east" in n.text
    assert "wheeled robot" in n.text


def test_unknown_signal_kind_is_refused() -> None:
    with pytest.raises(ValueError, match="^signal_kind:"):
        narrate(pushed_event(), "battery")
