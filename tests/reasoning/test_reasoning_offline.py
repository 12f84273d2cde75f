"""The offline reasoner ranks the true cause first from geometry and language."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from reasoning_events import covariance_event, pushed_event

from dfm2.reasoning.base import Candidate, Experience
from dfm2.reasoning.narration import narrate
from dfm2.reasoning.offline import OfflineCauseReasoner, OfflineHazardLister, OfflineReasonerConfig


@pytest.fixture(scope="module")
def reasoner() -> OfflineCauseReasoner:
    return OfflineCauseReasoner()


def _candidate(label: str, pos, onset, heading: float = 0.0) -> Candidate:
    d = np.asarray(pos, dtype=float) - onset
    c, s = np.cos(heading), np.sin(heading)
    rel = (c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
    return Candidate(label, tuple(pos), rel, float(np.linalg.norm(d)))


def _push_experience(candidates) -> Experience:
    event = pushed_event(push_dir=(0.0, 1.0))  # pushed north: the source is south
    n = narrate(event, "tracking_error")
    return Experience(
        "e1",
        "tracking_error",
        n.text,
        n.facts,
        candidates=tuple(candidates),
        onset_position_m=event.samples.x_obs[0],
        drift_direction_world=np.array(n.facts["drift_vector_m"]),
    )


def test_upwind_fan_beats_a_nearer_box_downwind(reasoner: OfflineCauseReasoner) -> None:
    onset = np.array([5.0, 5.0, 1.5])
    cands = [
        _candidate("cardboard box", (5.5, 6.0, 1.2), onset),  # nearer, but down-drift
        _candidate("industrial floor fan", (6.0, 3.6, 1.4), onset),  # up-drift
        _candidate("wooden crate", (8.0, 3.4, 1.0), onset),
        _candidate("storage rack", (6.0, 7.0, 2.0), onset),
    ]
    att = reasoner.infer(_push_experience(cands))
    assert att.ok and att.causes[0].description == "industrial floor fan"
    assert att.causes[0].confidence > 0.5
    assert len(att.causes) <= 3 and att.latency_s >= 0.0


def test_covariance_event_blames_the_textureless_sheet(reasoner: OfflineCauseReasoner) -> None:
    n = narrate(covariance_event(), "cov_trace", heading_rad=0.0)
    onset = np.array([0.0, 0.0, 0.3])
    cands = [
        _candidate("blue barrel", (1.5, 0.5, 0.4), onset),
        _candidate("white bedsheet on the wall", (2.0, -0.3, 0.8), onset),
        _candidate("cardboard box", (1.0, -1.0, 0.2), onset),
    ]
    exp = Experience(
        "e2",
        "cov_trace",
        n.text,
        n.facts,
        candidates=tuple(cands),
        onset_position_m=onset,
        robot="wheeled robot",
    )
    assert reasoner.infer(exp).causes[0].description == "white bedsheet on the wall"


def test_an_unfamiliar_name_that_looks_like_a_vent_is_named_by_its_look(reasoner) -> None:
    onset = np.array([5.0, 5.0, 1.5])
    vent = replace(_candidate("floor register", (6.0, 3.6, 0.2), onset), looks_like_cause=0.6)
    box = replace(_candidate("cardboard box", (5.5, 6.0, 1.2), onset), looks_like_cause=0.2)
    assert reasoner.mechanism_prior(["floor register"], "tracking_error")[0] < 0.4
    att = reasoner.infer(_push_experience([box, vent]))
    assert att.ok and att.causes[0].description == "floor register"
    names_only = OfflineCauseReasoner(OfflineReasonerConfig(mechanism_cue="name"))
    assert names_only.infer(_push_experience([box, vent])).causes == ()  # nothing plausible
    # the default cue is the look alone: a familiar name that looks like nothing is not
    # named; "max" keeps the name's prior, and an unmeasured look falls back to the name
    fan = replace(_candidate("industrial floor fan", (6.0, 3.6, 1.4), onset), looks_like_cause=0.0)
    assert reasoner.config.mechanism_cue == "look"
    assert reasoner.infer(_push_experience([box, fan])).causes == ()
    larger = OfflineCauseReasoner(OfflineReasonerConfig(mechanism_cue="max"))
    assert larger.infer(_push_experience([box, fan])).causes[0].description == fan.label
    unmeasured = replace(fan, looks_like_cause=None)
    assert reasoner.infer(_push_experience([box, unmeasured])).causes[0].description == fan.label


def test_an_unknown_mechanism_cue_is_refused_naming_the_choices() -> None:
    with pytest.raises(ValueError, match="mechanism_cue: must be one of"):
        OfflineReasonerConfig(mechanism_cue="colour")


def test_no_candidates_and_broken_input_never_raise(reasoner: OfflineCauseReasoner) -> None:
    att = reasoner.infer(_push_experience([]))
    assert att.ok and att.causes == ()
    bad = Experience(
        "e3", "battery", "", {}, candidates=(Candidate("x", (0, 0, 0), (0, 0, 0), 1.0),)
    )
    att = reasoner.infer(bad)
    assert not att.ok and "signal_kind" in (att.error or "")


def test_anticipative_lister_lists_hazard_lookalikes_not_boxes() -> None:
    lister = OfflineHazardLister()
    listed = lister.list_hazards(
        [],
        [
            "industrial floor fan",
            "parked forklift",
            "cardboard box",
            "wooden crate",
            "step ladder",
            "industrial floor fan",
        ],
    )
    names = {h.description for h in listed}
    assert {"industrial floor fan", "parked forklift", "step ladder"} <= names
    assert "cardboard box" not in names and "wooden crate" not in names
    assert all(h.clearance_m > 0 for h in listed)
    assert lister.list_hazards([], []) == ()


def test_a_cause_that_cannot_push_is_never_named(reasoner: OfflineCauseReasoner) -> None:
    onset = np.array([5.0, 5.0, 1.5])
    near_wall = [  # up-drift and close, but none of them moves air
        _candidate("wall", (5.0, 4.2, 1.5), onset),
        _candidate("coiled hose", (5.5, 4.0, 1.0), onset),
        _candidate("fire extinguisher", (4.0, 4.0, 0.5), onset),
    ]
    att = reasoner.infer(_push_experience(near_wall))
    assert att.ok and att.causes == () and "no plausible cause" in att.raw_response
    with_fan = [*near_wall, _candidate("pedestal floor fan", (7.0, 3.0, 1.4), onset)]
    att = reasoner.infer(_push_experience(with_fan))
    assert [c.description for c in att.causes] == ["pedestal floor fan"]
    assert att.causes[0].confidence == pytest.approx(1.0)


def test_the_plausibility_floor_is_a_setting() -> None:
    loose = OfflineCauseReasoner(OfflineReasonerConfig(min_mechanism_prior=0.0))
    onset = np.array([5.0, 5.0, 1.5])
    att = loose.infer(_push_experience([_candidate("wall", (5.0, 4.2, 1.5), onset)]))
    assert [c.description for c in att.causes] == ["wall"]
