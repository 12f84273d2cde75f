"""DangerEntry: validation, normalisation and the JSON dict round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest
from library_factories import ENCODER_ID, make_entries, make_entry

from dfm2.library import DangerEntry


def _minimal(**overrides: object) -> DangerEntry:
    kwargs: dict[str, object] = {
        "description": "industrial floor fan",
        "embedding": np.array([3.0, 4.0]),
        "encoder_id": ENCODER_ID,
        "signal_kind": "tracking_error",
    }
    kwargs.update(overrides)
    return DangerEntry(**kwargs)  # type: ignore[arg-type]


def test_embedding_is_float32_unit_and_read_only() -> None:
    entry = _minimal()
    assert entry.embedding.dtype == np.float32
    np.testing.assert_allclose(entry.embedding, [0.6, 0.8], rtol=1e-7)
    with pytest.raises(ValueError):
        entry.embedding[0] = 1.0
    assert entry.cause_centers_m.shape == (0, 3)
    assert entry.cause_centers_m.dtype == np.float64
    assert entry.updated_at_s == entry.created_at_s
    assert len(entry.entry_id) == 32


def test_inputs_are_copied() -> None:
    centers = np.zeros((2, 3))
    entry = _minimal(cause_centers_m=centers)
    centers[0, 0] = 99.0
    assert entry.cause_centers_m[0, 0] == 0.0


@pytest.mark.parametrize(
    "embedding", [np.zeros(4), np.array([1.0, np.nan]), np.array([np.inf, 1.0]), np.ones((2, 2))]
)
def test_bad_embedding_names_embedding(embedding: np.ndarray) -> None:
    with pytest.raises(ValueError, match=r"^embedding"):
        _minimal(embedding=embedding)


@pytest.mark.parametrize(
    ("overrides", "name"),
    [
        ({"cause_centers_m": np.zeros((2, 2))}, "cause_centers_m"),
        ({"encoder_id": ""}, "encoder_id"),
        ({"signal_kind": 3}, "signal_kind"),
        ({"encounter_count": 0}, "encounter_count"),
        ({"created_at_s": float("nan")}, "created_at_s"),
        ({"metadata": {"x": object()}}, "metadata"),
        ({"field": {"length_scale_xy_m": 1.0}}, "field"),
    ],
)
def test_bad_arguments_are_named(overrides: dict[str, object], name: str) -> None:
    with pytest.raises(ValueError, match=rf"^{name}"):
        _minimal(**overrides)


def test_dict_round_trip_through_json_is_exact() -> None:
    for entry in make_entries(12, seed=3):
        again = DangerEntry.from_dict(json.loads(json.dumps(entry.to_dict())))
        assert again == entry
        assert again.embedding.tobytes() == entry.embedding.tobytes()
        assert again.cause_centers_m.tobytes() == entry.cause_centers_m.tobytes()
        assert again.field == entry.field


def test_equality_sees_a_one_ulp_change() -> None:
    entry = make_entry(np.random.default_rng(0), n_voxels=3)
    d = entry.to_dict()
    d["cause_centers_m"][1][2] = float(np.nextafter(d["cause_centers_m"][1][2], np.inf))
    assert DangerEntry.from_dict(d) != entry


@pytest.mark.parametrize(
    "key",
    [
        "entry_id",
        "description",
        "embedding",
        "encoder_id",
        "signal_kind",
        "created_at_s",
        "updated_at_s",
    ],
)
def test_from_dict_missing_key_is_named(key: str) -> None:
    data = make_entry(np.random.default_rng(1)).to_dict()
    del data[key]
    with pytest.raises(ValueError, match=rf"^{key}: missing key"):
        DangerEntry.from_dict(data)


def test_from_dict_bad_field_names_field() -> None:
    data = make_entry(np.random.default_rng(2)).to_dict()
    del data["field"]["noise_var"]
    with pytest.raises(ValueError, match=r"^field: .*noise_var"):
        DangerEntry.from_dict(data)


def test_from_dict_refuses_non_dict() -> None:
    with pytest.raises(ValueError, match=r"^entry"):
        DangerEntry.from_dict([1, 2])  # type: ignore[arg-type]
