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


def _entry_dict() -> dict:
    return make_entry(np.random.default_rng(4), 1, n_voxels=2).to_dict()


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (("colour",), "red", r"^colour: unknown key in danger entry"),
        (("field", "lengthscale"), 1.0, r"^field: lengthscale: unknown key in field params"),
        (("created_at_s",), "1700000000", r"^created_at_s: must be a number of unix seconds"),
        (("updated_at_s",), True, r"^updated_at_s: must be a number of unix seconds"),
        (("created_at_s",), -1.0, r"^created_at_s: -1.0 s is outside 1970-01-01"),
        (("updated_at_s",), 1e300, r"^updated_at_s: 1e\+300 s is outside"),
        (("created_at_s",), float("inf"), r"^created_at_s: must be finite"),
        (("embedding", 3), "0.5", r"^embedding: must hold numbers only, got '0.5'"),
        (("embedding", 0), True, r"^embedding: must hold numbers only, got True"),
        (("cause_centers_m", 1, 2), None, r"^cause_centers_m: must hold numbers only, got None"),
        (("encounter_count",), 2.0, r"^encounter_count: must be an int"),
        (("metadata",), [], r"^metadata: must be a dict"),
        (("label",), 7, r"^label: must be a string"),
        (("field",), [1.0], r"^field: expected a dict or null, got list"),
        (("field", "n_samples"), 2.5, r"^field: n_samples: must be an int >= 0"),
        (("field", "n_samples"), -3, r"^field: n_samples: must be an int >= 0"),
        (("field", "sum_sq"), float("nan"), r"^field: sum_sq: contains 1 non-finite"),
        (("field", "weight_mean", 1), "2", r"^field: weight_mean: must hold numbers only"),
        (("field", "config"), "fast", r"^field: config: must be a dict"),
    ],
)
def test_from_dict_refuses_unknown_keys_and_bad_types(
    path: tuple, value: object, message: str
) -> None:
    data = _entry_dict()
    *parents, last = path
    target = data
    for key in parents:
        target = target[key]
    target[last] = value
    with pytest.raises(ValueError, match=message):
        DangerEntry.from_dict(data)


def test_from_dict_accepts_the_optional_keys_left_out() -> None:
    data = _entry_dict()
    for key in ("field", "cause_centers_m", "encounter_count", "label", "metadata"):
        del data[key]
    entry = DangerEntry.from_dict(data)
    assert (entry.field, entry.n_voxels, entry.encounter_count) == (None, 0, 1)
    assert (entry.label, entry.metadata) == (None, {})
