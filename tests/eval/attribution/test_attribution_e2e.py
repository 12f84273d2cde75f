"""End to end: fly, build the attribution dataset, reload it and score it (slow)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dfm2.eval.attribution.dataset import (
    AttributionDatasetConfig,
    aisle_flight,
    build_dataset,
    event_truth,
    load_dataset,
    scene_scenario,
    visible_labels,
)
from dfm2.eval.attribution.evaluate import evaluate_attribution
from dfm2.monitor.events import make_event
from dfm2.reasoning.offline import OfflineCauseReasoner, OfflineHazardLister
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.drone.scenario import HazardSpec
from dfm2.sim.drone.warehouse import generate
from truth_helpers import hand_perception, seen


def test_config_validates_and_interleaves_scenes() -> None:
    cfg = AttributionDatasetConfig(split="tune", cluttered_seeds=range(1, 4), sparse_seeds=(7,))
    assert cfg.scenes() == [("cluttered", 1), ("sparse", 7), ("cluttered", 2), ("cluttered", 3)]
    test = AttributionDatasetConfig()  # the test split's scenes by default
    assert test.cluttered_seeds == tuple(range(100_001, 100_031))
    assert test.sparse_seeds == tuple(range(100_101, 100_131))
    assert AttributionDatasetConfig(split="tune").sparse_seeds == tuple(range(101, 131))
    for bad in (
        {"n_events_min": 0},
        {"max_flights": 1.5},
        {"min_wind_mps": -1.0},
        {"sparse_keep_fraction": 2.0},
        {"cluttered_seeds": (0,)},
        {"cluttered_seeds": (), "sparse_seeds": ()},
        {"anticipative_period_s": 0.0},
        {"split": "holdout"},
    ):
        with pytest.raises(ValueError, match=next(iter(bad)).split("_seeds")[0]):
            AttributionDatasetConfig(**{"split": "tune", **bad})
    with pytest.raises(ValueError, match="cluttered_seeds: every seed must lie in the test split"):
        AttributionDatasetConfig(cluttered_seeds=(5,))


def test_sparse_scene_and_aisle_crop() -> None:
    base = generate(1)
    sparse = scene_scenario(base, "sparse", 1, 0.1)
    decoys = [c for c in base.clutter if c.decoy]
    assert all(c in sparse.clutter for c in decoys)
    assert len(sparse.clutter) - len(decoys) < 0.2 * (len(base.clutter) - len(decoys))
    assert scene_scenario(base, "cluttered", 1, 0.1) is base
    cfg = AttributionDatasetConfig()
    aisle = base.world.aisles[2]
    flown, path = aisle_flight(base, aisle, cfg)
    y = aisle.start_m[1]
    assert path[0].tolist() == [aisle.start_m[0] - 2.0, y, 1.5]
    assert flown.robot.start_m == tuple(path[0]) and flown.robot.goal_m == tuple(path[1])
    assert flown.robot.max_speed_mps == cfg.max_speed_mps > 1.5  # room to catch up
    assert all(c.decoy or abs(c.center_m[1] - y) <= 3.0 for c in flown.clutter)
    assert flown.hazards == base.hazards and 0 < len(flown.clutter) < len(base.clutter)


def _event(x_obs) -> object:
    x = np.asarray(x_obs, dtype=float)
    t = np.arange(len(x)) * 0.05
    return make_event(
        t,
        np.full(len(x), 0.5),
        x,
        x,
        onset_s=t[0],
        offset_s=t[-1] + 0.05,
        threshold=0.2,
        truncated=False,
    )


def test_ground_truth_is_the_strongest_hazard_or_unexplained() -> None:
    fan = HazardSpec("fan", "pedestal fan", (0.0, 0.0, 1.5), 0.0, 6.0, 0.8)
    vent = HazardSpec("vent", "floor air vent", (2.0, 3.0, 0.2), 0.0, 3.0, 0.8)
    none = BoxSet.from_boxes([])
    in_jet = _event([[1.0, 0.0, 1.5], [1.5, 0.1, 1.5], [2.0, 0.2, 1.5]])
    t = event_truth(in_jet, [vent, fan], none, 1.0, scene="cluttered", seed=1, flight_id="f")
    assert t.true_label == "pedestal fan" and t.hazard_kind == "fan"
    assert t.true_position_m == (0.0, 0.0, 1.5) and t.wind_mps > 4.0
    assert t.runner_up_label == "floor air vent" and t.runner_up_wind_mps < 0.1
    far = _event([[10.0, 10.0, 1.5], [10.5, 10.0, 1.5]])
    u = event_truth(far, [vent, fan], none, 1.0, scene="sparse", seed=2, flight_id="f")
    assert u.true_label is None and u.true_position_m is None and u.scene == "sparse"


def test_visible_labels_ignore_floor_wall_and_specks() -> None:
    from dfm2.monitor.buffer import Frame

    lab = np.ones((10, 10), dtype=np.int32)
    lab[:, :3], lab[:, 3:6], lab[0, 9] = 2, 3, 4
    frame = Frame(
        0.0, np.zeros((10, 10, 3), np.uint8), np.ones((10, 10), np.float32), np.eye(3), np.eye(4)
    )
    names = {1: "floor", 2: "wall", 3: "box fan", 4: "bucket"}
    perception = hand_perception(names)  # the oracle: every object named truly
    seen(perception, frame, lab)
    assert visible_labels(frame, perception, AttributionDatasetConfig()) == ["box fan"]


@pytest.mark.slow
def test_small_build_reloads_and_scores(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    cfg = AttributionDatasetConfig(  # the oracle: every object in view is a candidate, named truly
        split="tune",
        n_events_min=9,
        cluttered_seeds=(1,),
        sparse_seeds=(),
        aisles_per_scene=1,
        max_flights=1,
        perception="oracle",
    )
    messages: list[str] = []
    index = build_dataset(tmp_path / "ds", cfg, progress=messages.append)
    assert index.counts["flights"] == 1 and len(messages) == 1
    assert index.counts["attributable"] >= 1 and not index.counts["complete"]
    doc = json.loads((tmp_path / "ds" / "index.json").read_text())
    assert doc["config"]["aisles_per_scene"] == 1 and doc["events"] == list(index.event_ids)
    ds = load_dataset(tmp_path / "ds")
    assert [e.event_id for e in ds.events] == list(index.event_ids)
    ev = ds.attributable_events[0]
    assert ev.truth.scene == "cluttered" and ev.truth.wind_mps > 1.0
    assert ev.experience.keyframes and ev.experience.narrative
    assert ev.truth.true_label in {c.label for c in ev.experience.candidates}
    (flight,) = ds.flights
    assert [q.t_s for q in flight.queries][:2] == [0.0, 4.0]
    assert all(q.frame.rgb.shape[2] == 3 for q in flight.queries)
    assert any(q.visible_labels for q in flight.queries)
    res = evaluate_attribution(ds, OfflineCauseReasoner(), OfflineHazardLister())
    assert res.failures == {"post_hoc": 0, "anticipative": 0}
    assert res.post_hoc.mrr == 1.0  # the fan that blew the robot off its path
    assert res.anticipative.n_queries == len(flight.queries)
