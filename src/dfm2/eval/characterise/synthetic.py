"""A built-in synthetic disturbance with known parameters, sampled along straight passes.

Used by ``dfm2 characterise``, by the field-recovery tests and
by ``benchmarks/bench_disturbance.py``. The ground truth is itself a voxel kernel
field, so fitted parameters can be compared against known values.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import check_finite_tuple_fields, check_number_fields
from dfm2.disturbance.kernel import anisotropic_kernel_sum

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SyntheticFanConfig:
    """A fan-like hazard: a vertical grid of voxels (the fan face) in the plane x = 0.

    Attributes
    ----------
    grid_y, grid_z: voxel columns / rows of the fan face (grid_y·grid_z voxels).
    voxel_size_m: spacing of the voxel grid [m].
    face_center_m: centre of the fan face (x, y, z) [m, world].
    intensity: true A (signal units per unit φ_ker); offset: true b (noise floor).
    length_scale_xy_m, length_scale_z_m: true ℓxy, ℓz [m].
    noise_std: std of the additive Gaussian measurement noise (signal units).
    passes: (x [m], z [m]) of each straight pass flown along +y.
    pass_half_length_m: each pass runs from y = −half to y = +half.
    samples_per_pass: evenly spaced samples on each pass.
    """

    grid_y: int = 5
    grid_z: int = 4
    voxel_size_m: float = 0.2
    face_center_m: tuple[float, float, float] = (0.0, 0.0, 1.5)
    intensity: float = 0.8
    offset: float = 0.05
    length_scale_xy_m: float = 0.7
    length_scale_z_m: float = 0.4
    noise_std: float = 0.05
    passes: tuple[tuple[float, float], ...] = ((0.5, 1.5), (1.0, 2.0))
    pass_half_length_m: float = 2.5
    samples_per_pass: int = 20

    def __post_init__(self) -> None:
        lengths = ("voxel_size_m", "length_scale_xy_m", "length_scale_z_m", "pass_half_length_m")
        check_number_fields(self, lengths, strict=True)
        check_number_fields(self, ("noise_std",))
        check_number_fields(self, ("intensity", "offset"), low=-math.inf)
        check_finite_tuple_fields(self, ("face_center_m", "passes"))

    def to_dict(self) -> dict:
        """Plain dict for writing beside results."""
        return asdict(self)


@dataclass(frozen=True)
class SyntheticFanData:
    """Voxel centres and noisy samples along the passes (truth in ``config``)."""

    centers_m: FloatArray  # (V, 3)
    X_m: FloatArray  # (N, 3) sample positions
    d: FloatArray  # (N,) noisy observed signal
    config: SyntheticFanConfig


def fan_voxel_centers(cfg: SyntheticFanConfig) -> FloatArray:
    """(grid_y·grid_z, 3) centres of the fan face's voxels [m, world]."""
    ys = (np.arange(cfg.grid_y) - (cfg.grid_y - 1) / 2) * cfg.voxel_size_m
    zs = (np.arange(cfg.grid_z) - (cfg.grid_z - 1) / 2) * cfg.voxel_size_m
    yy, zz = np.meshgrid(ys, zs, indexing="ij")
    c = np.stack([np.zeros(yy.size), yy.ravel(), zz.ravel()], axis=1)
    return c + np.asarray(cfg.face_center_m)


def truth_mean(cfg: SyntheticFanConfig, X_m: FloatArray) -> FloatArray:
    """Noiseless true signal A·φ_ker(X) + b at X (N, 3) [m, world]."""
    phi = anisotropic_kernel_sum(
        X_m, fan_voxel_centers(cfg), (cfg.length_scale_xy_m, cfg.length_scale_z_m)
    )
    return cfg.intensity * phi + cfg.offset


def sample_passes(cfg: SyntheticFanConfig, rng: np.random.Generator) -> SyntheticFanData:
    """Sample the truth plus Gaussian noise along the configured straight passes."""
    ys = np.linspace(-cfg.pass_half_length_m, cfg.pass_half_length_m, cfg.samples_per_pass)
    X = np.vstack(
        [np.stack([np.full_like(ys, x), ys, np.full_like(ys, z)], axis=1) for x, z in cfg.passes]
    )
    X[:, 1] += cfg.face_center_m[1]
    d = truth_mean(cfg, X) + rng.normal(0.0, cfg.noise_std, len(X))
    return SyntheticFanData(fan_voxel_centers(cfg), X, d, cfg)
