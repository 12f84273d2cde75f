"""Wheeled events in the attribution dataset: corridor runs become cov_trace experiences
whose ground truth is the sheet or torch the degradation model blamed."""

from __future__ import annotations

from pathlib import Path

import pytest

from dfm2.eval.attribution.dataset import AttributionDatasetConfig, build_dataset, load_dataset


def test_wheeled_seeds_are_configurable() -> None:
    assert AttributionDatasetConfig(split="tune").wheeled_seeds == (1, 2, 3, 4)
    assert AttributionDatasetConfig().wheeled_seeds == (100_001, 100_002, 100_003, 100_004)
    assert AttributionDatasetConfig(split="tune", wheeled_seeds=[5]).wheeled_seeds == (5,)


@pytest.mark.slow
def test_corridor_runs_add_wheeled_events(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    cfg = AttributionDatasetConfig(
        split="tune",
        n_events_min=1,
        cluttered_seeds=(1,),
        sparse_seeds=(),
        aisles_per_scene=1,
        max_flights=2,
        wheeled_seeds=(2,),
    )
    messages: list[str] = []
    index = build_dataset(tmp_path / "ds", cfg, progress=messages.append)
    assert index.counts["flights"] == 2 and messages[-1].startswith("corridor-s2:")
    assert any(s["scene"] == "corridor" for s in index.scenes)
    ds = load_dataset(tmp_path / "ds")
    wheeled = [e for e in ds.events if e.truth.scene == "corridor"]
    assert wheeled, [e.event_id for e in ds.events]
    ok = [e for e in wheeled if e.attributable]
    assert ok and all(e.truth.hazard_kind in ("textureless", "ir") for e in ok)
    ev = ok[0]
    assert ev.experience.signal_kind == "cov_trace" and ev.experience.robot == "wheeled robot"
    assert "pose uncertainty" in ev.experience.narrative
    assert ev.truth.true_label in {c.label for c in ev.experience.candidates}
    (flight,) = [f for f in ds.flights if f.scene == "corridor"]
    assert flight.event_ids and flight.queries
