"""The perception-degradation model: inlier ratio, IR saturation, estimator covariance."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.sim.core.camera import camera_pose, intrinsics
from dfm2.sim.core.specs import CameraSpec
from dfm2.sim.ground.vo_model import (
    PoseEstimator,
    TorchSource,
    VOModelConfig,
    measure,
    torch_saturation,
    view_texture,
)

CFG = VOModelConfig()
H, W = 60, 80
WALL, SHEET = 2, 3  # instance ids
TEXTURE = np.array([0.0, CFG.floor_texture, 1.0, 0.0])
AMBIGUOUS = np.array([False, False, False, True])


def _view(sheet_fraction: float, depth_m: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    labels = np.full((H, W), WALL, dtype=np.int32)
    labels[:, : round(sheet_fraction * W)] = SHEET
    return labels, np.full((H, W), depth_m, dtype=np.float32)


def _mean_ratio(sheet_fraction: float, per_torch=(), seed: int = 0, n: int = 40) -> float:
    rng = np.random.default_rng(seed)
    tex, alias, _ = view_texture(*_view(sheet_fraction), TEXTURE, AMBIGUOUS, CFG)
    ratios = [
        measure(tex, alias, np.array(per_torch), 0.0, CFG, rng).inlier_ratio for _ in range(n)
    ]
    return float(np.mean(ratios))


def test_inlier_ratio_falls_as_a_textureless_sheet_fills_the_view() -> None:
    ratios = [_mean_ratio(f) for f in (0.0, 0.5, 0.9)]
    assert ratios[0] > 0.8
    assert ratios[0] > ratios[1] > ratios[2]
    assert ratios[2] < 0.3


def test_far_pixels_count_less_and_missing_depth_counts_zero() -> None:
    labels, _ = _view(0.0)
    near = view_texture(labels, np.full((H, W), 2.0), TEXTURE, AMBIGUOUS, CFG)[0]
    far = view_texture(labels, np.full((H, W), 4 * CFG.vo_range_m), TEXTURE, AMBIGUOUS, CFG)[0]
    none = view_texture(labels, np.full((H, W), np.inf), TEXTURE, AMBIGUOUS, CFG)[0]
    assert near == pytest.approx(1.0) and far == pytest.approx(1 / 16) and none == 0.0


def _torch_at(distance_m: float, facing: bool) -> tuple[TorchSource, np.ndarray, np.ndarray]:
    spec = CameraSpec(W, H, 90.0)
    T = camera_pose(np.array([0.0, 0.0, 0.5]), 0.0, spec, 0.0)  # looking along +x
    pos = np.array([distance_m, 0.0, 0.5])
    direction = np.array([-1.0, 0.0, 0.0]) if facing else np.array([1.0, 0.0, 0.0])
    torch = TorchSource(pos, direction, np.radians(20.0), 8.0, 1.0)
    return torch, T, intrinsics(spec)


def test_a_torch_facing_the_camera_saturates_it_and_drops_the_inlier_ratio() -> None:
    depth = np.full((H, W), 10.0)
    torch, T, K = _torch_at(2.0, facing=True)
    s = torch_saturation([torch], T, K, depth)
    assert s.shape == (1,) and s[0] > 0.8
    away, _, _ = _torch_at(2.0, facing=False)
    assert torch_saturation([away], T, K, depth)[0] == 0.0
    far, _, _ = _torch_at(9.0, facing=True)
    assert torch_saturation([far], T, K, depth)[0] == 0.0  # beyond its range
    occluded = np.full((H, W), 1.0)  # a wall 1 m ahead hides the torch at 2 m
    assert torch_saturation([torch], T, K, occluded)[0] == 0.0
    behind = TorchSource(np.array([-2.0, 0.0, 0.5]), np.array([1.0, 0.0, 0.0]), 0.35, 8.0, 1.0)
    assert torch_saturation([behind], T, K, depth)[0] == 0.0  # not in the image
    assert _mean_ratio(0.0, per_torch=[s[0]]) < 0.5 * _mean_ratio(0.0)


def test_covariance_grows_when_matches_drop_and_shrinks_with_good_updates() -> None:
    rng = np.random.default_rng(3)
    est = PoseEstimator(np.zeros(3), CFG, rng)
    good_view = view_texture(*_view(0.0), TEXTURE, AMBIGUOUS, CFG)
    bad_view = view_texture(*_view(1.0), TEXTURE, AMBIGUOUS, CFG)
    traces = []
    for k in range(60):  # 2 s good, 2 s of a sheet filling the view, 2 s good
        est.predict(0.5, 0.0, 0.1)
        tex, alias, _ = bad_view if 20 <= k < 40 else good_view
        m = measure(tex, alias, np.zeros(0), 0.0, CFG, rng)
        applied = est.update(np.array([0.05 * (k + 1), 0.0, 0.0]), m)
        assert applied == (m.n_inliers >= CFG.min_inliers)
        traces.append(est.cov_trace)
    good, bad, again = np.mean(traces[10:20]), traces[39], np.mean(traces[50:60])
    assert bad > 10 * good
    assert np.all(np.diff(traces[20:40]) > 0)  # no update while lost: Σ only grows
    assert again < 2 * good
    assert np.allclose(est.cov, est.cov.T)


def test_weaker_updates_leave_more_uncertainty() -> None:
    def steady(sheet: float) -> float:
        rng = np.random.default_rng(1)
        est = PoseEstimator(np.zeros(3), CFG, rng)
        tex, alias, _ = view_texture(*_view(sheet), TEXTURE, AMBIGUOUS, CFG)
        for _ in range(50):
            est.predict(0.5, 0.0, 0.1)
            est.update(est.mean, measure(tex, alias, np.zeros(0), 0.0, CFG, rng))
        return est.cov_trace

    assert steady(0.0) < steady(0.45) < steady(1.0)


def test_same_seed_same_measurements() -> None:
    tex, alias, _ = view_texture(*_view(0.4), TEXTURE, AMBIGUOUS, CFG)
    a = [measure(tex, alias, np.zeros(0), 0.3, CFG, np.random.default_rng(5)) for _ in range(2)]
    assert (a[0].n_matches, a[0].n_inliers) == (a[1].n_matches, a[1].n_inliers)


def test_bad_input_names_the_argument() -> None:
    labels, depth = _view(0.0)
    with pytest.raises(ValueError, match="labels"):
        view_texture(labels[:10], depth, TEXTURE, AMBIGUOUS, CFG)
    with pytest.raises(ValueError, match="pose_xy_yaw"):
        PoseEstimator(np.array([0.0, np.nan, 0.0]), CFG, np.random.default_rng(0))
    with pytest.raises(ValueError, match="pose_xy_yaw"):
        PoseEstimator(np.zeros(2), CFG, np.random.default_rng(0))
    est = PoseEstimator(np.zeros(3), CFG, np.random.default_rng(0))
    with pytest.raises(ValueError, match="dt_s"):
        est.predict(0.5, 0.0, -0.1)
    with pytest.raises(ValueError, match="max_features"):
        VOModelConfig(max_features=-1.0)
    with pytest.raises(ValueError, match="inlier_keep"):
        VOModelConfig(inlier_keep=1.5)
    with pytest.raises(ValueError, match="T_world_cam"):
        torch, _, K = _torch_at(2.0, True)
        torch_saturation([torch], np.full((4, 4), np.nan), K, depth)
