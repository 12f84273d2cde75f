"""The simulated encoder's feature noise: the compiled draws are NumPy's float32
``standard_normal`` to the last bit, and the encoder's features and detection masks
are those of the former formulation, bit for bit."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from scipy import ndimage

from dfm2.monitor.buffer import Frame
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.truth import SceneTruth
from dfm2.sim.perception import SimulatedPerception, appearance_class, model, perception_preset
from dfm2.sim.perception.noise import add_standard_normal_f32, noisy_unit_rows

FAN = "industrial floor fan"
ZIGGURAT_R = 3.6541528853610087963519472518  # |z| beyond it only from the tail branch


def _numpy(out: np.ndarray, scale: float, seed: list[int]) -> np.ndarray:
    """The former formulation: ``out + standard_normal(float32) * float32(scale)``."""
    noise = np.random.default_rng(seed).standard_normal(out.shape, dtype=np.float32)
    return out + noise * np.float32(scale)


@pytest.mark.parametrize("n", [1, 2, 7, 384, 264_960])
def test_the_draws_are_numpys_to_the_last_bit(n: int) -> None:
    for s in range(6):
        base = np.random.default_rng(s).standard_normal(n).astype(np.float32)
        got = add_standard_normal_f32(base.copy(), 0.05 / 19.6, np.random.default_rng([3, s]))
        want = _numpy(base, 0.05 / 19.6, [3, s])
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), (n, s)


def test_every_branch_of_the_ziggurat_matches_over_millions_of_draws() -> None:
    # [7, 72] and [7, 74]: streams whose rejection test comes out differently in
    # float32 and in double (NumPy's C compares in double) within 300 000 draws
    seeds = [[7, 72], [7, 74], *([11, s] for s in range(12))]
    tail = 0
    for seed in seeds:
        out = np.zeros(300_000, np.float32)
        add_standard_normal_f32(out, 1.0, np.random.default_rng(seed))
        want = np.random.default_rng(seed).standard_normal(out.shape, dtype=np.float32)
        assert np.array_equal(out, want), seed
        assert np.array_equal(np.signbit(out), np.signbit(want) & (want != 0)), seed
        tail += int(np.count_nonzero(np.abs(want) > ZIGGURAT_R))
    assert tail > 100  # the tail branch ran (≈ 2.6e-4 of the draws)


def _former_unit_rows(out: np.ndarray, scale: float, rng) -> np.ndarray:
    """The former last lines of the simulated encoder: noise, then unit rows."""
    if rng is not None:
        out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(scale)
    out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    return out


@pytest.mark.parametrize("d", [1, 7, 8, 9, 100, 128, 129, 257, 384, 1000])
def test_noisy_unit_rows_are_numpys_noise_and_norm_to_the_last_bit(d: int) -> None:
    # lengths on each side of NumPy's pairwise-summation thresholds (8, 128)
    rng = np.random.default_rng(d)
    for s in range(4):
        x = (rng.standard_normal((30, d)) * rng.uniform(0.01, 100.0)).astype(np.float32)
        x[0] = 0.0  # a row of nothing: divided by the 1e-12 floor
        for draws in (None, [9, s]):
            got = noisy_unit_rows(
                x.copy(), 0.01, None if draws is None else np.random.default_rng(draws)
            )
            want = _former_unit_rows(
                x.copy(), 0.01, None if draws is None else np.random.default_rng(draws)
            )
            assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), (d, s, draws)
    with pytest.raises(ValueError, match=r"out: an \(N, D\) array"):
        noisy_unit_rows(np.zeros(4, np.float32), 1.0, None)


def test_a_two_dimensional_block_takes_the_draws_in_row_major_order() -> None:
    out = np.ones((23, 384), np.float32)
    add_standard_normal_f32(out, 0.01, np.random.default_rng([1, 2, 3]))
    assert np.array_equal(out, _numpy(np.ones((23, 384), np.float32), 0.01, [1, 2, 3]))


@pytest.mark.parametrize("shape", [(1, 1), (90, 120), (7, 5000), (33, 17)])
def test_a_label_images_crc_is_that_of_its_int64_bytes(shape) -> None:
    labels = np.random.default_rng(1).integers(0, 40, shape).astype(np.int32)
    assert model._crc_int64(labels) == zlib.crc32(labels.astype(np.int64).tobytes())


def test_what_it_cannot_draw_from_or_into_is_refused() -> None:
    with pytest.raises(ValueError, match="out: a C-contiguous float32"):
        add_standard_normal_f32(np.zeros(4), 1.0, np.random.default_rng(1))
    with pytest.raises(ValueError, match="out: a C-contiguous float32"):
        add_standard_normal_f32(np.zeros((4, 4), np.float32).T, 1.0, np.random.default_rng(1))
    used = np.random.default_rng(1)
    used.integers(0, 2**32, dtype=np.uint32)  # leaves half a 64-bit output kept
    with pytest.raises(ValueError, match="rng: a fresh PCG64"):
        add_standard_normal_f32(np.zeros(4, np.float32), 1.0, used)
    with pytest.raises(ValueError, match="rng: a fresh PCG64"):
        mt = np.random.Generator(np.random.MT19937(1))
        add_standard_normal_f32(np.zeros(4, np.float32), 1.0, mt)


class _TextStub:
    """Unit (T, 384) text vectors seeded by the text (the MiniLM model is not needed
    to compare two formulations of the same features)."""

    def encode(self, texts) -> np.ndarray:
        rows = [np.random.default_rng(zlib.crc32(t.encode())).standard_normal(384) for t in texts]
        v = np.asarray(rows, np.float32).reshape(-1, 384)
        return v / np.linalg.norm(v, axis=1, keepdims=True)


def _frames(truth: SceneTruth, n: int) -> list[Frame]:
    """``n`` views of a fan and a shelf on the floor, 4 m ahead (camera at the origin,
    RDF); no pixel shows nothing (id 0)."""
    H, W = 60, 80
    K = np.array([[60.0, 0.0, W / 2], [0.0, 60.0, H / 2], [0.0, 0.0, 1.0]])
    frames = []
    for k in range(n):
        labels = np.full((H, W), 1, np.int32)
        labels[10 + k % 3 : 40, 5:30] = 2
        labels[20:55, 45 - k % 4 : 75] = 3
        depth = np.full((H, W), 4.0, np.float32)
        f = Frame(0.1 * k, np.zeros((H, W, 3), np.uint8), depth, K, np.eye(4))
        truth.record(f.t_s, labels, f.T_world_cam)
        frames.append(f)
    return frames


def test_the_encoders_features_and_detections_are_the_former_ones_bit_for_bit(monkeypatch):
    truth = SceneTruth()
    boxes = [((-1.0, 0.0, 4.0), (1.0, 1.0, 1.0), 0.0), ((1.5, 0.0, 4.0), (1.0, 2.0, 1.0), 0.0)]
    truth.reset({1: "floor", 2: FAN, 3: "metal shelf"}, BoxSet.from_boxes(boxes))
    frames = _frames(truth, 12)
    embedder = _TextStub()

    def views(unit_rows, boxes_of) -> list[tuple[np.ndarray, list]]:
        monkeypatch.setattr(model, "noisy_unit_rows", unit_rows)
        monkeypatch.setattr(model, "index_boxes", boxes_of)
        enc = SimulatedPerception(perception_preset("realistic", detect_max=0.6), embedder, truth)
        return [
            (
                enc.encode_frame(f).features.copy(),
                [(d.name, d.mask, d.confidence) for d in enc.detect(f)],
            )
            for f in frames
        ]

    def whole_image(inv, n):  # the former masks: effective == id over the whole image
        return np.tile([0, inv.shape[0], 0, inv.shape[1]], (n, 1))

    new = views(noisy_unit_rows, model.index_boxes)
    old = views(_former_unit_rows, whole_image)
    for (a, dets_a), (b, dets_b) in zip(new, old, strict=True):
        assert a.shape == (8, 10, 384) and a.dtype == np.float32
        assert np.array_equal(a.view(np.uint32), b.view(np.uint32))
        assert [(n, c) for n, _, c in dets_a] == [(n, c) for n, _, c in dets_b]
        pairs = zip(dets_a, dets_b, strict=True)
        assert all(np.array_equal(m, mm) for (_, m, _), (_, mm, _) in pairs)
    assert not np.array_equal(new[0][0], new[1][0])  # each frame its own draws
    np.testing.assert_allclose(np.linalg.norm(new[0][0], axis=-1), 1.0, atol=1e-5)
    # a missed fan's pixels are blanked to nothing: the floor's mask may grow over
    # their edge (its jitter, ≤ 3 px), never over the rest
    checked, fan_names = 0, {FAN, *appearance_class(FAN).look_alikes}
    for f, (_, dets) in zip(frames, new, strict=True):
        masks = {name: m for name, m, _ in dets}
        if "floor" in masks and not masks.keys() & fan_names:
            fan_core = ndimage.binary_erosion(truth.labels_at(f.t_s) == 2, iterations=3)
            assert fan_core.any() and not (masks["floor"] & fan_core).any()
            checked += 1
    assert checked  # some view missed the fan and saw the floor
