"""Perception-degradation model: a simulator stand-in for an RGB-D visual-odometry
front end and the pose estimator it feeds (paper §VII; documented in docs/corridor.md).

It is a *model*, not a VO implementation: no features are detected in the rendered
image. Instead, what a feature-based front end (RTAB-Map's RGB-D odometry in the
paper) depends on is measured from each rendered frame's instance labels and depth:

1. **Textured view.** Every instance has a texture level in [0, 1] (walls and
   objects 1, floor and ceiling ``floor_texture`` / ``ceiling_texture``, bedsheets
   ≈ 0, nothing in view 0). A pixel contributes its texture × a range weight (1 up
   to ``vo_range_m``, (range / depth)² beyond: far features are few and imprecise;
   0 nearer than ``min_depth_m`` or with no depth). ``textured`` is the mean over
   the image; ``aliasing`` the same mean of the *ambiguous* instances (large uniform
   surfaces, which produce wrong matches).
2. **IR saturation.** A torch saturates the camera when its lens projects into the
   image unoccluded (rendered depth at its pixel not nearer than it), the camera is
   inside its beam cone and within its range: s = intensity · (1 − (α/half-angle)²)⁺ ·
   (1 − (d/range)²)⁺; torches combine as 1 − Π(1 − s). A fraction ``bloom_fraction`` · s
   of the image is washed out.
3. **Matches.** Expected true matches μ_in = ``max_features`` · textured · (1 − bloom)
   · exp(−|ω| / ``blur_rate_radps``) (turning blurs and shrinks the overlap); expected
   wrong matches μ_out = ``base_outliers`` + ``aliasing_outliers`` · aliasing +
   ``ir_outliers`` · s. Both are Poisson draws (seeded); RANSAC keeps each true
   match with ``inlier_keep`` and lets each wrong one through with ``outlier_pass``.
   inlier ratio = inliers / matches (0 with no matches).
4. **Pose estimator** (:class:`PoseEstimator`), an EKF on (x, y, yaw): every control
   step a prediction from wheel odometry (true speeds with seeded relative noise and
   a per-episode gyro bias; the filter assumes process noise ``q_*``), and on every
   frame with at least ``min_inliers`` inliers a VO update of the pose against the
   local feature map, modelled as the true pose plus noise of covariance
   R = R₀ · (``ref_inliers`` / inliers) / max(inlier ratio, 0.05)². Fewer or worse
   matches → weaker updates → Σ grows; no update below ``min_inliers`` → dead
   reckoning, Σ grows with the motion and the estimate drifts with the odometry
   errors. The estimate is what the robot navigates on.

Every parameter is in :class:`VOModelConfig`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import as_float_array, check_positive

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class VOModelConfig:
    """All parameters of the degradation model and estimator (module docstring)."""

    max_features: float = 400.0
    """features a fully textured view yields (before blur and bloom)."""

    floor_texture: float = 0.15
    """texture level of the floor, in [0, 1]."""

    ceiling_texture: float = 0.15
    """texture level of the ceiling, in [0, 1]."""

    vo_range_m: float = 5.0
    """features count fully up to this depth [m], (range / depth)² beyond."""

    min_depth_m: float = 0.25
    """pixels nearer than this [m] give no features."""

    base_outliers: float = 25.0
    """expected wrong matches of any view."""

    aliasing_outliers: float = 400.0
    """expected wrong matches added by a view full of ambiguous surfaces."""

    ir_outliers: float = 250.0
    """expected wrong matches added by a fully saturating torch."""

    inlier_keep: float = 0.92
    """RANSAC keeps each true match with this probability."""

    outlier_pass: float = 0.05
    """RANSAC lets each wrong match through with this probability."""

    blur_rate_radps: float = 2.0
    """yaw rate [rad/s] at which blur leaves 1/e of the true matches."""

    bloom_fraction: float = 0.9
    """fraction of the image a full torch saturation washes out."""

    min_inliers: int = 80
    """fewest inliers for a VO update (fewer: dead reckoning)."""

    ref_inliers: float = 300.0
    """inlier count at which the VO update has covariance R₀."""

    vo_sigma_xy_m: float = 0.03
    """R₀ position std of a VO update [m]."""

    vo_sigma_yaw_rad: float = 0.01
    """R₀ yaw std of a VO update [rad]."""

    odom_speed_noise: float = 0.04
    """relative std of the wheel-odometry speed."""

    odom_yaw_rate_noise_radps: float = 0.02
    """std of the odometry yaw rate [rad/s]."""

    odom_yaw_bias_radps: float = 0.02
    """std of the per-episode gyro bias [rad/s]."""

    q_xy_m2ps: float = 0.02
    """filter's position process noise [m²/s]."""

    q_yaw_rad2ps: float = 0.002
    """filter's yaw process noise [rad²/s]."""

    q_speed_rel: float = 0.1
    """filter's relative speed process noise."""

    initial_sigma_xy_m: float = 0.02
    """initial position std of the estimate [m]."""

    initial_sigma_yaw_rad: float = 0.01
    """initial yaw std of the estimate [rad]."""

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            allow_zero = name not in (
                "max_features",
                "vo_range_m",
                "ref_inliers",
                "blur_rate_radps",
            )
            check_positive(value, name, allow_zero=allow_zero)
        for name in (
            "floor_texture",
            "ceiling_texture",
            "inlier_keep",
            "outlier_pass",
            "bloom_fraction",
        ):
            if getattr(self, name) > 1.0:
                raise ValueError(f"{name}: must be in [0, 1], got {getattr(self, name)!r}")


@dataclass(frozen=True)
class TorchSource:
    """A torch as the model sees it: lens (3,) [m], beam direction (3,) unit, half-angle
    [rad], range [m], intensity [0, 1]."""

    position_m: FloatArray
    direction: FloatArray
    half_angle_rad: float
    range_m: float
    intensity: float


@dataclass(frozen=True)
class VOMeasurement:
    """What the front end reports for one frame.

    textured, aliasing: weighted image fractions (step 1); saturation: combined torch
    s (step 2) and per_torch (T,); n_matches, n_inliers, inlier_ratio (step 3);
    textureless_ids: instance ids of ambiguous surfaces in view, their pixel counts.
    """

    textured: float
    aliasing: float
    saturation: float
    per_torch: FloatArray
    n_matches: int
    n_inliers: int
    inlier_ratio: float
    aliasing_pixels: dict[int, int]


def view_texture(
    labels: NDArray[np.integer],
    depth_m: NDArray[np.floating],
    texture_by_id: FloatArray,
    ambiguous_by_id: NDArray[np.bool_],
    config: VOModelConfig,
) -> tuple[float, float, dict[int, int]]:
    """(textured, aliasing, {ambiguous id: pixels}) of one (H, W) label/depth frame.

    texture_by_id (I,) and ambiguous_by_id (I,) are indexed by instance id; ids outside
    [0, I) count as texture 0, not ambiguous."""
    lab = np.asarray(labels)
    dep = np.asarray(depth_m, dtype=np.float64)
    if lab.shape != dep.shape or lab.ndim != 2:
        raise ValueError(f"labels: shape {lab.shape} must equal depth_m's {dep.shape} (H, W)")
    tex = np.asarray(texture_by_id, dtype=float)
    amb = np.asarray(ambiguous_by_id, dtype=bool)
    ok = (lab >= 0) & (lab < len(tex))
    ids = np.where(ok, lab, 0)
    t = np.where(ok, tex[ids], 0.0)
    a = np.where(ok, amb[ids], False)
    r = config.vo_range_m
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(dep <= r, 1.0, (r / dep) ** 2)
    w = np.where(np.isfinite(dep) & (dep >= config.min_depth_m), w, 0.0)
    textured = float(np.mean(t * w))
    aliasing = float(np.mean(a * w))
    amb_ids, counts = np.unique(ids[a & (w > 0)], return_counts=True)
    return textured, aliasing, dict(zip(amb_ids.tolist(), counts.tolist(), strict=True))


def torch_saturation(
    torches: list[TorchSource],
    T_world_cam: FloatArray,
    K: FloatArray,
    depth_m: NDArray[np.floating],
) -> FloatArray:
    """(T,) saturation s of each torch at this camera pose (step 2 of the docstring)."""
    if not torches:
        return np.zeros(0)
    T = as_float_array(T_world_cam, "T_world_cam")
    P = np.stack([t.position_m for t in torches])  # (T, 3)
    B = np.stack([t.direction for t in torches])
    cam = T[:3, 3]
    u = cam[None] - P
    d = np.linalg.norm(u, axis=1)
    cos_a = np.einsum("tk,tk->t", u, B) / np.maximum(d, 1e-9)
    alpha = np.arccos(np.clip(cos_a, -1.0, 1.0))
    half = np.array([t.half_angle_rad for t in torches])
    rng_m = np.array([t.range_m for t in torches])
    inten = np.array([t.intensity for t in torches])
    s = (
        inten
        * np.clip(1.0 - (alpha / half) ** 2, 0.0, 1.0)
        * np.clip(1.0 - (d / rng_m) ** 2, 0.0, 1.0)
    )
    pc = (P - cam[None]) @ T[:3, :3]  # camera frame (T, 3), OpenCV RDF
    H, W = np.asarray(depth_m).shape
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u_px = K[0, 0] * pc[:, 0] / z + K[0, 2]
        v_px = K[1, 1] * pc[:, 1] / z + K[1, 2]
    inside = (z > 0.05) & (u_px >= -0.5) & (u_px <= W - 0.5) & (v_px >= -0.5) & (v_px <= H - 0.5)
    col = np.clip(np.round(np.nan_to_num(u_px)).astype(int), 0, W - 1)
    row = np.clip(np.round(np.nan_to_num(v_px)).astype(int), 0, H - 1)
    seen = np.asarray(depth_m, dtype=float)[row, col]
    unoccluded = ~(seen < z - 0.3)
    return np.where(inside & unoccluded, s, 0.0)


def measure(
    textured: float,
    aliasing: float,
    per_torch: FloatArray,
    yaw_rate_radps: float,
    config: VOModelConfig,
    rng: np.random.Generator,
    aliasing_pixels: dict[int, int] | None = None,
) -> VOMeasurement:
    """Matches, inliers and inlier ratio (step 3) from the view statistics."""
    c = config
    sat = float(1.0 - np.prod(1.0 - np.asarray(per_torch, dtype=float)))
    bloom = min(c.bloom_fraction * sat, 1.0)
    blur = float(np.exp(-abs(float(yaw_rate_radps)) / c.blur_rate_radps))
    mu_in = c.max_features * textured * (1.0 - bloom) * blur
    mu_out = c.base_outliers + c.aliasing_outliers * aliasing + c.ir_outliers * sat
    good, bad = int(rng.poisson(max(mu_in, 0.0))), int(rng.poisson(max(mu_out, 0.0)))
    inliers = int(rng.binomial(good, c.inlier_keep)) + int(rng.binomial(bad, c.outlier_pass))
    matches = good + bad
    ratio = inliers / matches if matches else 0.0
    return VOMeasurement(
        textured,
        aliasing,
        sat,
        np.asarray(per_torch, float),
        matches,
        inliers,
        ratio,
        dict(aliasing_pixels or {}),
    )


class PoseEstimator:
    """EKF on (x, y, yaw) fed by wheel odometry and VO updates (step 4)."""

    def __init__(
        self, pose_xy_yaw: FloatArray, config: VOModelConfig, rng: np.random.Generator
    ) -> None:
        self.config = config
        self.rng = rng
        self.mean = as_float_array(pose_xy_yaw, "pose_xy_yaw", ndim=1, last_dim=3).copy()
        c = config
        self.cov = np.diag([c.initial_sigma_xy_m**2] * 2 + [c.initial_sigma_yaw_rad**2])
        self.yaw_bias_radps = float(rng.normal(0.0, c.odom_yaw_bias_radps))
        self.updated = False

    def predict(self, v_true_mps: float, w_true_radps: float, dt_s: float) -> None:
        """Dead-reckon with noisy wheel odometry over ``dt_s``; grow Σ."""
        c, dt = self.config, check_positive(dt_s, "dt_s")
        v = float(v_true_mps) * (1.0 + self.rng.normal(0.0, c.odom_speed_noise))
        w = (
            float(w_true_radps)
            + self.yaw_bias_radps
            + self.rng.normal(0.0, c.odom_yaw_rate_noise_radps)
        )
        x, y, yaw = self.mean
        mid = yaw + 0.5 * w * dt
        self.mean = np.array(
            [x + v * dt * np.cos(mid), y + v * dt * np.sin(mid), _wrap(yaw + w * dt)]
        )
        F = np.array(
            [[1.0, 0.0, -v * dt * np.sin(mid)], [0.0, 1.0, v * dt * np.cos(mid)], [0, 0, 1.0]]
        )
        q_xy = c.q_xy_m2ps * dt + (c.q_speed_rel * v * dt) ** 2
        Q = np.diag([q_xy, q_xy, c.q_yaw_rad2ps * dt + (c.q_speed_rel * w * dt) ** 2])
        self.cov = F @ self.cov @ F.T + Q
        self.updated = False

    def update(self, true_pose_xy_yaw: FloatArray, meas: VOMeasurement) -> bool:
        """VO update (if enough inliers); returns whether it was applied."""
        c = self.config
        if meas.n_inliers < c.min_inliers:
            return False
        scale = (c.ref_inliers / meas.n_inliers) / max(meas.inlier_ratio, 0.05) ** 2
        R = np.diag([c.vo_sigma_xy_m**2] * 2 + [c.vo_sigma_yaw_rad**2]) * scale
        z = np.asarray(true_pose_xy_yaw, dtype=float) + np.sqrt(np.diag(R)) * self.rng.normal(
            size=3
        )
        innov = z - self.mean
        innov[2] = _wrap(innov[2])
        S = self.cov + R
        G = self.cov @ np.linalg.inv(S)
        self.mean = self.mean + G @ innov
        self.mean[2] = _wrap(self.mean[2])
        I_G = np.eye(3) - G
        self.cov = I_G @ self.cov @ I_G.T + G @ R @ G.T  # Joseph form: stays symmetric PSD
        self.updated = True
        return True

    @property
    def cov_trace(self) -> float:
        """Tr(Σ) [m² + rad²]."""
        return float(np.trace(self.cov))

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.tolist(), "cov": self.cov.tolist(), "bias": self.yaw_bias_radps}


def _wrap(a: float) -> float:
    return float(np.arctan2(np.sin(a), np.cos(a)))
