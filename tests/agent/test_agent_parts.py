"""Agent building blocks without the simulator: fit targets, silhouette-aware depth,
hazard map tracking, field fitting modes and online write-back."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dfm2.agent import AgentConfig
from dfm2.agent.hazard_map import HazardVoxelMap, cell_consistent_depth
from dfm2.agent.hazard_terms import sphere_cost, thin_points
from dfm2.agent.instance_fields import InstanceFields
from dfm2.agent.learning import fit_cause_field
from dfm2.agent.stage_configs import PerceptionConfig, TransferConfig
from dfm2.agent.stages import StageError, cause_query, check_field
from dfm2.agent.targets import PeakHoldStream, peak_hold
from dfm2.disturbance import ShapePrior, ShapePriorTable, VoxelKernelField
from dfm2.library import DangerEntry, DangerLibrary
from dfm2.monitor.buffer import Frame
from dfm2.reasoning.base import Candidate
from dfm2.sim.perception import SimulatedPerception
from truth_helpers import hand_perception, seen

H, W = 120, 160
FAN = "industrial floor fan"
LABELS = {1: "concrete wall", 2: FAN, 3: "cardboard box"}


def _frame(t_s: float = 0.0, fan_cols: tuple[int, int] = (30, 70)) -> tuple[Frame, np.ndarray]:
    """Camera at (0, 0, 1.5) looking along +x; a wall at 6 m, a fan at 3 m, a box."""
    labels = np.full((H, W), 1, dtype=np.int32)
    depth = np.full((H, W), 6.0, dtype=np.float32)
    labels[40:90, fan_cols[0] : fan_cols[1]] = 2
    depth[40:90, fan_cols[0] : fan_cols[1]] = 3.0
    labels[40:90, 100:140] = 3
    depth[40:90, 100:140] = 3.0
    f = 80.0
    K = np.array([[f, 0.0, (W - 1) / 2], [0.0, f, (H - 1) / 2], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = [0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]
    T[:3, 3] = [0.0, 0.0, 1.5]
    return Frame(t_s, np.zeros((H, W, 3), np.uint8), depth, K, T), labels


@pytest.fixture(scope="module")
def encoder() -> SimulatedPerception:
    return hand_perception(LABELS)


def test_forward_peak_hold_matches_a_brute_force_window_and_streams_identically() -> None:
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.03, 0.07, 200))
    nu = rng.random(200)
    want = np.array([nu[(t >= ti) & (t <= ti + 1.0)].max() for ti in t])
    np.testing.assert_array_equal(peak_hold(t, nu, 1.0), want)
    stream, got = PeakHoldStream(1.0), []
    for ti, vi in zip(t, nu, strict=True):
        got += [v for _, v in stream.push(ti, np.zeros(3), vi)]
    assert len(got) > 170  # the last window_s of samples are still pending
    np.testing.assert_array_equal(got, want[: len(got)])
    with pytest.raises(ValueError, match="^nu:"):
        peak_hold(t, nu[:-1], 1.0)


def test_cell_consistent_depth_keeps_each_cells_nearest_substantial_surface() -> None:
    depth = np.full((16, 24), 6.0, dtype=np.float32)
    depth[:, :6] = 3.0  # cell columns 0-7: 6 px near, 2 px far → far pixels dropped
    depth[0, 12] = np.inf
    depth[:, 16:19] = 2.0  # cell columns 16-23: an object on 3/8 of the cell, in front
    depth[0, 23] = 0.5  # one stray near pixel is no surface
    out = cell_consistent_depth(depth, 8)
    assert np.all(out[:, :6] == 3.0) and np.all(np.isnan(out[:, 6:8]))
    assert np.all(out[:, 8:12] == 6.0) and np.isnan(out[0, 12])
    assert np.all(out[:, 16:19] == 2.0) and np.all(np.isnan(out[:, 19:]))


def test_thin_points_and_spheres_around_voxels() -> None:
    pts = np.array([[0.05, 0.05, 0.05], [0.15, 0.1, 0.1], [1.05, 0.0, 0.0]])
    thin = thin_points(pts, 0.4)
    assert thin.shape == (2, 3)
    np.testing.assert_allclose(np.sort(thin[:, 0]), [0.1, 1.05])
    from dfm2.agent.hazard_map import InstanceTrack

    tr = InstanceTrack(0, 0, pts, 1.0, 0.0, 0.0)
    cost = sphere_cost([tr], 1.5, 0.4)
    assert cost.cost(np.array([[2.4, 0.0, 0.0]]))[0] > 0  # 1.35 m from the far voxel
    assert cost.cost(np.array([[2.7, 0.0, 0.0]]))[0] == 0.0
    assert sphere_cost([], 1.5, 0.4) is None


def test_a_tracks_centroid_follows_its_voxels() -> None:
    from dfm2.agent.hazard_map import InstanceTrack

    tr = InstanceTrack(0, 0, np.array([[0.0, 0.0, 0.0], [2.0, 4.0, 1.0]]), 1.0, 0.0, 0.0)
    c = tr.centroid_m
    np.testing.assert_array_equal(c, [1.0, 2.0, 0.5])
    c += 10.0  # the caller's copy
    np.testing.assert_array_equal(tr.centroid_m, [1.0, 2.0, 0.5])
    tr.centers_m = np.array([[4.0, 0.0, 2.0]])  # a refresh gives the track new voxels
    np.testing.assert_array_equal(tr.centroid_m, [4.0, 0.0, 2.0])


def test_hazard_map_finds_tracks_and_keeps_their_id_while_they_grow(encoder) -> None:
    cfg = PerceptionConfig(voxel_size_m=0.2, match_threshold=0.6)
    hmap = HazardVoxelMap(encoder.embedding_dim, cfg)
    emb = encoder.encode_text([FAN])
    f0 = seen(encoder, *_frame(0.0, (30, 50)))
    hmap.integrate(encoder.encode_frame(f0), f0, emb)
    (tr,) = hmap.refresh(0.0)
    assert tr.entry_index == 0 and not tr.seeded
    assert np.all(np.abs(tr.centers_m[:, 0] - 3.0) < 0.3)  # on the fan, 3 m ahead
    assert tr.centers_m[:, 1].min() > 0.3  # left of the image centre (world +y), not the box
    n0, id0 = tr.n_voxels, tr.track_id
    f1 = seen(encoder, *_frame(0.1, (30, 70)))
    hmap.integrate(encoder.encode_frame(f1), f1, emb)
    (tr1,) = hmap.refresh(0.1)
    assert tr1.track_id == id0 and tr1.version == 1 and tr1.n_voxels > n0
    hmap.seed(tr1.centers_m, emb[0], 0, 0.2)
    assert hmap.refresh(0.2)[0].seeded
    assert hmap.integrate(encoder.encode_frame(f1), f1, np.zeros((0, 384))) == 0


def _samples(rng: np.random.Generator, n: int, z: float | None = None):
    C = np.array([[0.0, 0.0, 1.0], [0.0, 0.2, 1.0], [0.0, 0.0, 1.2]])
    X = np.column_stack(
        [
            rng.uniform(-3, 3, n),
            rng.uniform(-3, 3, n),
            np.full(n, z) if z is not None else rng.uniform(0.5, 2.5, n),
        ]
    )
    truth = VoxelKernelField(fixed_length_scales_m=(0.9, 0.5)).fit(C, X[:4], np.ones(4))
    phi = truth.kernel_features(X)
    return C, X, 0.4 * phi + 0.02 + 0.01 * rng.standard_normal(n)


def test_fit_modes_follow_the_evidence() -> None:
    rng = np.random.default_rng(1)
    lib, cfg = DangerLibrary("test", 3), AgentConfig()
    emb = np.array([1.0, 0.0, 0.0], np.float32)
    C, X, d = _samples(rng, 300)
    f, info = fit_cause_field(FAN, emb, C, X, d, lib, ShapePriorTable(), cfg)
    assert info["mode"] == "free" and f.intensity_ > 0
    assert f.length_scale_xy_ == pytest.approx(0.9, rel=0.15)
    _, X1, d1 = _samples(rng, 300, z=1.0)  # one altitude: ℓz not identifiable
    f, info = fit_cause_field(FAN, emb, C, X1, d1, lib, ShapePriorTable(), cfg)
    assert info["mode"] == "free-xy" and f.length_scale_z_ == cfg.fit.default_length_scales_m[1]
    priors = ShapePriorTable({FAN: ShapePrior(1.1, 0.4)})
    f, info = fit_cause_field(FAN, emb, C, X, d, lib, priors, cfg)
    assert info["mode"] == "class-prior" and f.length_scales_m == (1.1, 0.4)
    f, info = fit_cause_field(FAN, emb, C, X[:5], d[:5], lib, ShapePriorTable(), cfg)
    assert info["mode"] == "fixed-default"
    lib.add(
        DangerEntry(
            description=FAN,
            embedding=emb,
            encoder_id="test",
            signal_kind="tracking_error",
            field=f.to_params(),
            cause_centers_m=C,
        )
    )
    f2, info = fit_cause_field(FAN, emb, C + 5.0, X + 5.0, d, lib, ShapePriorTable(), cfg)
    assert info["mode"] == "refine" and f2.n_samples_ == 5 + 300


def test_check_field_refuses_fields_that_do_not_explain_the_breach() -> None:
    rng = np.random.default_rng(2)
    C, X, d = _samples(rng, 200)
    cfg, rec = AgentConfig(), {}
    good = VoxelKernelField().fit(C, X, d)
    check_field(FAN, good, X, 0.1, cfg, rec)
    assert rec["fit"]["peak_excess"] > 0.1
    flat = VoxelKernelField(fixed_length_scales_m=(0.9, 0.5)).fit(C, X, np.full(200, 0.05))
    with pytest.raises(StageError, match="does not explain a breach") as exc:
        check_field(FAN, flat, X, 0.1, cfg, {})
    assert exc.value.stage == "fit"


def _fan_library(field: VoxelKernelField, cause_m: np.ndarray) -> tuple[DangerLibrary, DangerEntry]:
    """A library holding one fan entry with ``field`` fitted on cause voxels ``cause_m``."""
    lib = DangerLibrary("test", 3)
    entry = DangerEntry(
        description=FAN,
        embedding=np.array([1.0, 0, 0], np.float32),
        encoder_id="test",
        signal_kind="tracking_error",
        field=field.to_params(),
        cause_centers_m=cause_m,
    )
    return lib, lib.add(entry)


def _transfer(**changes: object) -> TransferConfig:
    """Transfer settings with no spread, no completion and no sample spacing, changed."""
    plain = TransferConfig(
        instance_spread=0.0, complete_partial_views=False, online_sample_spacing_m=0.0
    )
    return replace(plain, **changes)  # type: ignore[arg-type]


def test_online_samples_are_written_back_exactly() -> None:
    rng = np.random.default_rng(3)
    C, X, d = _samples(rng, 60)
    field = VoxelKernelField(fixed_length_scales_m=(0.9, 0.5)).fit(C, X[:30], d[:30])
    lib, entry = _fan_library(field, C)
    from dfm2.agent.hazard_map import InstanceTrack

    inst = C + np.array([10.0, 0.0, 0.0])  # a re-identified instance elsewhere
    track = InstanceTrack(7, 0, inst, 1.0, 0.0, 0.0)
    fields = InstanceFields(lib, _transfer(online_radius_m=3.0, online_writeback_samples=1000))
    (f_inst,) = fields.fields_for([track])
    X2, d2 = X[30:] + np.array([10.0, 0.0, 0.0]), d[30:]
    used = [fields.observe(x, v, [track]) for x, v in zip(X2, d2, strict=True)]
    assert fields.online_samples == sum(used) > 10
    assert f_inst.n_samples_ == 30 + sum(used)
    assert fields.write_back() == sum(used)
    new = lib.get(entry.entry_id).field
    want = field.transfer(inst).partial_fit(X2[used], d2[used])
    assert new.n_samples == want.n_samples_
    np.testing.assert_allclose(new.weight_mean, want.weight_mean_, rtol=1e-9)
    assert fields.write_back() == 0  # nothing pending any more


def test_online_samples_closer_than_the_spacing_are_skipped() -> None:
    rng = np.random.default_rng(4)
    C, X, d = _samples(rng, 30)
    field = VoxelKernelField(fixed_length_scales_m=(0.9, 0.5)).fit(C, X, d)
    lib, _ = _fan_library(field, C)
    from dfm2.agent.hazard_map import InstanceTrack

    track = InstanceTrack(7, 0, C, 1.0, 0.0, 0.0)
    fields = InstanceFields(
        lib,
        _transfer(online_radius_m=3.0, online_writeback_samples=1000, online_sample_spacing_m=0.25),
    )
    fields.fields_for([track])
    x0 = C.mean(axis=0) + np.array([0.0, 1.0, 0.0])
    # hovering: 40 samples at one spot count once; a pass at 7.5 cm per sample
    # counts one sample per 0.25 m (every 4th)
    hover = [fields.observe(x0, 0.01, [track]) for _ in range(40)]
    assert sum(hover) == 1
    path = x0 + np.arange(1, 21)[:, None] * np.array([0.075, 0.0, 0.0])
    passed = [fields.observe(x, 0.01, [track]) for x in path]
    assert sum(passed) == 5 and passed[3] and not passed[0]
    assert fields.online_samples == 6


def test_reidentified_partial_instances_are_weighted_up_and_widened() -> None:
    from dfm2.agent.hazard_map import InstanceTrack

    rng = np.random.default_rng(4)
    C, X, d = _samples(rng, 60)
    field = VoxelKernelField(fixed_length_scales_m=(0.9, 0.5)).fit(C, X, d)
    cause = np.array([[x, y, z] for x in range(5) for y in range(4) for z in range(2)]) * 0.2
    lib, _ = _fan_library(field, cause)  # 40 cause voxels
    away = np.array([10.0, 0.0, 1.0])

    def track(i: int, n: int, seeded: bool = False) -> InstanceTrack:
        return InstanceTrack(i, 0, cause[:n] + away, 1.0, 0.0, 0.0, seeded=seeded)

    fields = InstanceFields(lib, _transfer(instance_spread=0.5, complete_partial_views=True))
    sliver, blob, tiny, whole = fields.fields_for(
        [track(1, 10), track(2, 8), track(3, 3), track(4, 40)]
    )
    assert sliver.voxel_weight == pytest.approx(4.0) and sliver.instance_spread == 0.5
    assert blob.voxel_weight == pytest.approx(5.0)  # 40 / 8, at the cap
    assert tiny.voxel_weight == 1.0  # below complete_min_voxels: not a view of a fan
    assert whole.voxel_weight == 1.0  # the whole object mapped: nothing to complete
    capped = InstanceFields(lib, _transfer(complete_partial_views=True, max_voxel_weight=2.0))
    assert capped.fields_for([track(5, 10)])[0].voxel_weight == pytest.approx(2.0)
    (met,) = fields.fields_for([track(6, 10, seeded=True)])
    assert (met.voxel_weight, met.instance_spread) == (1.0, 0.0)  # the object it met
    plain = InstanceFields(lib, _transfer()).fields_for([track(7, 10)])[0]
    assert (plain.voxel_weight, plain.instance_spread) == (1.0, 0.0)


def test_a_named_candidate_is_grounded_by_its_own_look_anything_else_by_text() -> None:
    texts = {"box fan": np.array([0.0, 0.0, 1.0], np.float32)}
    asked: list[str] = []

    def encode_text(items):
        asked.extend(items)
        return np.stack([texts.get(t, np.array([1.0, 0.0, 0.0], np.float32)) for t in items])

    seen_fan = Candidate("box fan", (1, 2, 1), (1, 0, 0), 1.0, appearance=(0.0, 3.0, 4.0))
    unmeasured = Candidate("crate", (2, 2, 1), (2, 0, 0), 2.0)
    q = cause_query("box fan", [unmeasured, seen_fan], encode_text)
    np.testing.assert_allclose(q, [0.0, 0.6, 0.8], atol=1e-7)  # its look, normalised
    assert asked == []  # no text needed
    np.testing.assert_array_equal(cause_query("crate", [unmeasured], encode_text), [1, 0, 0])
    np.testing.assert_array_equal(cause_query("box fan", [], encode_text), [0, 0, 1])
    assert asked == ["crate", "box fan"]
