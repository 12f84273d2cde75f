"""SimLabelEncoder, the MiniLM embedder and the encoder registry (MiniLM loaded once)."""

from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest

from dfm2.monitor.buffer import Frame
from dfm2.perception import (
    ENCODERS,
    DenseFeatures,
    SimLabelEncoder,
    SimLabelEncoderConfig,
    make_encoder,
    minilm_text_embedder,
)
from dfm2.perception.text import MiniLMTextEmbedder

NAMES = {1: "floor", 2: "desk fan", 3: "cardboard box", 4: "metal shelving rack"}


def _frame(labels: np.ndarray, t_s: float = 0.0) -> Frame:
    H, W = labels.shape
    return Frame(
        t_s=t_s,
        rgb=np.zeros((H, W, 3), np.uint8),
        depth_m=np.ones((H, W), np.float32),
        K=np.array([[50.0, 0, W / 2], [0, 50.0, H / 2], [0, 0, 1]]),
        T_world_cam=np.eye(4),
        labels=labels.astype(np.int32),
    )


def _split(H: int, W: int, col: int, left: int = 2, right: int = 3) -> np.ndarray:
    labels = np.full((H, W), right, np.int32)
    labels[:, :col] = left
    return labels


@pytest.fixture(scope="module")
def embedder() -> MiniLMTextEmbedder:
    return minilm_text_embedder()


@pytest.fixture(scope="module")
def table(embedder: MiniLMTextEmbedder) -> dict[str, np.ndarray]:
    texts = [*NAMES.values(), "empty space"]
    return dict(zip(texts, embedder.encode(texts), strict=True))


def _encoder(embedder: MiniLMTextEmbedder, **fields: object) -> SimLabelEncoder:
    return SimLabelEncoder(NAMES, SimLabelEncoderConfig(**fields), embedder)


def test_minilm_embedder_shapes_norm_and_cache(embedder: MiniLMTextEmbedder) -> None:
    out = embedder.encode(["fan", "cardboard box", "fan"])
    assert out.shape == (3, 384) and out.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(out[0], out[2])
    assert {"fan", "cardboard box"} <= set(embedder.cache)
    assert embedder.encode([]).shape == (0, 384)
    assert minilm_text_embedder() is embedder
    with pytest.raises(ValueError, match="texts"):
        embedder.encode("fan")


def test_features_shape_dtype_norm_stride(embedder: MiniLMTextEmbedder) -> None:
    enc = _encoder(embedder)
    feats = enc.encode_frame(_frame(_split(40, 64, 20)))
    assert isinstance(feats, DenseFeatures)
    assert feats.features.shape == (5, 8, 384) and feats.features.dtype == np.float32
    assert feats.stride_px == enc.patch_stride_px == 8 and feats.image_shape == (40, 64)
    np.testing.assert_allclose(np.linalg.norm(feats.features, axis=-1), 1.0, atol=1e-5)
    assert enc.encoder_id == "sim-labels/all-MiniLM-L6-v2" and enc.embedding_dim == 384
    finer = _encoder(embedder, stride_px=4).encode_frame(_frame(_split(40, 64, 20)))
    assert finer.features.shape[:2] == (10, 16) and finer.stride_px == 4


def test_interior_cells_are_the_label_embedding(embedder, table) -> None:
    feats = _encoder(embedder, noise_std=0.0).encode_frame(_frame(_split(16, 32, 16))).features
    np.testing.assert_allclose(
        feats[:, :2], np.broadcast_to(table["desk fan"], (2, 2, 384)), atol=1e-6
    )
    np.testing.assert_allclose(
        feats[:, 2:], np.broadcast_to(table["cardboard box"], (2, 2, 384)), atol=1e-6
    )
    noisy = _encoder(embedder).encode_frame(_frame(_split(16, 32, 16))).features
    cos = noisy[:, :2] @ table["desk fan"]
    assert np.all(cos > 0.99) and np.all(cos < 1.0)


def test_not_divisible_by_stride_partial_cells_average_covered_pixels(embedder, table) -> None:
    labels = np.full((10, 13), 3, np.int32)
    labels[8:, :8] = 2  # the partial bottom-left cell (rows 8-9, cols 0-7) is all desk fan
    feats = _encoder(embedder, noise_std=0.0).encode_frame(_frame(labels))
    assert feats.features.shape == (2, 2, 384) and feats.image_shape == (10, 13)
    np.testing.assert_allclose(feats.features[1, 0], table["desk fan"], atol=1e-6)
    np.testing.assert_allclose(feats.features[0, 1], table["cardboard box"], atol=1e-6)


def test_edge_mixing_at_a_label_boundary(embedder, table) -> None:
    fan, box = table["desk fan"], table["cardboard box"]
    frame = _frame(_split(8, 24, 12))  # cell 1 (cols 8-15) is half fan, half box
    mixed = _encoder(embedder, noise_std=0.0).encode_frame(frame).features[0]
    expected = (fan + box) / np.linalg.norm(fan + box)
    np.testing.assert_allclose(mixed[1], expected, atol=1e-6)
    assert float(fan @ box) < float(mixed[1] @ fan) < 0.95
    np.testing.assert_allclose(mixed[0], fan, atol=1e-6)
    np.testing.assert_allclose(mixed[2], box, atol=1e-6)
    frame = _frame(_split(8, 24, 11))  # cell 1: 3 fan columns, 5 box columns
    hard = _encoder(embedder, noise_std=0.0, edge_mixing=False).encode_frame(frame).features[0]
    np.testing.assert_allclose(hard[1], box, atol=1e-6)


def test_label_zero_and_unknown_ids_are_nothing(embedder, table) -> None:
    labels = np.zeros((8, 16), np.int32)
    labels[:, 8:] = 99  # not in NAMES
    feats = _encoder(embedder, noise_std=0.0).encode_frame(_frame(labels)).features[0]
    np.testing.assert_allclose(feats[0], table["empty space"], atol=1e-6)
    np.testing.assert_allclose(feats[1], table["empty space"], atol=1e-6)
    other = _encoder(embedder, noise_std=0.0, nothing_text="floor").encode_frame(_frame(labels))
    np.testing.assert_allclose(other.features[0, 0], table["floor"], atol=1e-6)


def test_noise_is_deterministic_per_frame_and_seed(embedder) -> None:
    frame = _frame(_split(16, 32, 10), t_s=1.25)
    a = _encoder(embedder).encode_frame(frame).features
    np.testing.assert_array_equal(a, _encoder(embedder).encode_frame(frame).features)
    assert not np.array_equal(a, _encoder(embedder, seed=2).encode_frame(frame).features)
    later = _frame(_split(16, 32, 10), t_s=1.5)
    assert not np.array_equal(a, _encoder(embedder).encode_frame(later).features)


def test_encode_image_needs_labels(embedder) -> None:
    enc = _encoder(embedder)
    with pytest.raises(ValueError, match="encode_frame"):
        enc.encode_image(np.zeros((8, 8, 3), np.uint8))
    frame = _frame(_split(8, 8, 4))
    no_labels = Frame(frame.t_s, frame.rgb, frame.depth_m, frame.K, frame.T_world_cam, None)
    with pytest.raises(ValueError, match=r"frame\.labels"):
        enc.encode_frame(no_labels)


def test_set_label_names_switches_worlds(embedder, table) -> None:
    enc = SimLabelEncoder(None, SimLabelEncoderConfig(noise_std=0.0), embedder)
    frame = _frame(np.full((8, 8), 2, np.int32))
    with pytest.raises(ValueError, match="label_names"):
        enc.encode_frame(frame)
    enc.set_label_names({2: "desk fan"})
    np.testing.assert_allclose(enc.encode_frame(frame).features[0, 0], table["desk fan"], atol=1e-6)
    enc.set_label_names({2: "cardboard box"})
    np.testing.assert_allclose(
        enc.encode_frame(frame).features[0, 0], table["cardboard box"], atol=1e-6
    )
    assert enc.label_names == {2: "cardboard box"}
    with pytest.raises(ValueError, match="label_names"):
        enc.set_label_names({"two": "fan"})  # type: ignore[dict-item]


def test_encode_text_is_the_minilm_space(embedder, table) -> None:
    out = _encoder(embedder).encode_text(["desk fan"])
    np.testing.assert_allclose(out[0], table["desk fan"], atol=1e-6)


@pytest.mark.parametrize(
    ("field", "value"),
    [("stride_px", 0), ("stride_px", 2.5), ("noise_std", -0.1), ("seed", -1), ("nothing_text", "")],
)
def test_config_validation_names_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        SimLabelEncoderConfig(**{field: value})


def test_registry_builds_backends_by_name(embedder) -> None:
    assert {"sim-labels", "siglip", "naradio"} <= set(ENCODERS)
    enc = make_encoder("sim-labels", label_names=NAMES, stride_px=4, embedder=embedder)
    assert isinstance(enc, SimLabelEncoder) and enc.patch_stride_px == 4
    with pytest.raises(ValueError, match="unknown option"):
        make_encoder("sim-labels", stride=4)
