"""Disturbance characterisation (§IV-D): voxel-centric anisotropic kernel field
with a Bayesian intensity posterior and per-class shape priors."""

from dfm2.disturbance.base import DisturbanceModel, FieldParams, NotFittedError
from dfm2.disturbance.kernel import KernelTemplate, anisotropic_kernel_sum
from dfm2.disturbance.kernel_field import KernelFieldConfig, VoxelKernelField
from dfm2.disturbance.posterior import IntensityPosterior
from dfm2.disturbance.shape_prior import ShapePrior, ShapePriorTable

__all__ = [
    "DisturbanceModel",
    "FieldParams",
    "IntensityPosterior",
    "KernelFieldConfig",
    "KernelTemplate",
    "NotFittedError",
    "ShapePrior",
    "ShapePriorTable",
    "VoxelKernelField",
    "anisotropic_kernel_sum",
]
