"""The shared voxel kernel φ_ker(x) = Σ_j exp(−½ Q_ℓ(x − c_j)) and its fast evaluation.

Q_ℓ(δ) = (δx² + δy²)/ℓxy² + δz²/ℓz² (paper Eq. 4). Terms with Q_ℓ > cutoff² are
dropped. :class:`KernelTemplate` finds the voxels within the cut-off through a
``scipy.spatial.cKDTree`` built in the anisotropically scaled space where Q_ℓ is a
Euclidean distance, after a bounding-box test, so queries far from a hazard cost
almost nothing. :func:`anisotropic_kernel_sum` is the dense O(N·V) reference.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from dfm2._checks import as_points

FloatArray = NDArray[np.float64]

DEFAULT_CUTOFF_SIGMAS = 4.0
# Below this many (query point × voxel) pairs the kernel sum is evaluated directly;
# above it through the dual-tree search. Both give identical values.
_DIRECT_PAIRS_MAX = 20_000


class KernelTemplate:
    """φ_ker over fixed voxel centres (V, 3) [m, world] with length scales (ℓxy, ℓz) [m]."""

    def __init__(
        self,
        centers_m: FloatArray,
        length_scales_m: tuple[float, float],
        cutoff_sigmas: float = DEFAULT_CUTOFF_SIGMAS,
    ) -> None:
        self.centers_m = np.array(centers_m, dtype=float)
        self.length_scale_xy_m, self.length_scale_z_m = (float(v) for v in length_scales_m)
        self.cutoff_sigmas = float(cutoff_sigmas)
        # Scaled space: z stretched by ℓxy/ℓz so that Q_ℓ = ‖scaled δ‖² / ℓxy².
        self._scale = np.array([1.0, 1.0, self.length_scale_xy_m / self.length_scale_z_m])
        self._scaled_centers = self.centers_m * self._scale
        self._radius = self.cutoff_sigmas * self.length_scale_xy_m
        self._lo = self._scaled_centers.min(axis=0) - self._radius
        self._hi = self._scaled_centers.max(axis=0) + self._radius
        self._tree: cKDTree | None = None

    @property
    def length_scales_m(self) -> tuple[float, float]:
        """(ℓxy, ℓz) [m]."""
        return (self.length_scale_xy_m, self.length_scale_z_m)

    def moved_to(self, centers_m: FloatArray) -> KernelTemplate:
        """The same kernel shape on other voxel centres."""
        return KernelTemplate(centers_m, self.length_scales_m, self.cutoff_sigmas)

    def __call__(self, X: FloatArray) -> FloatArray:
        """φ_ker (N,) at validated positions X (N, 3) [m, world]."""
        phi = np.zeros(len(X))
        Xs = X * self._scale
        idx = np.flatnonzero(np.all((Xs >= self._lo) & (Xs <= self._hi), axis=1))
        if idx.size == 0:
            return phi
        inv_l2 = 1.0 / self.length_scale_xy_m**2
        cut2 = self.cutoff_sigmas**2
        if idx.size * len(self._scaled_centers) <= _DIRECT_PAIRS_MAX:
            diff = Xs[idx, None, :] - self._scaled_centers[None, :, :]
            q = np.einsum("nvk,nvk->nv", diff, diff) * inv_l2
            phi[idx] = np.where(q <= cut2, np.exp(-0.5 * q), 0.0).sum(axis=1)
            return phi
        if self._tree is None:
            self._tree = cKDTree(self._scaled_centers)
        pairs = cKDTree(Xs[idx]).sparse_distance_matrix(
            self._tree, self._radius, output_type="ndarray"
        )
        q = pairs["v"] ** 2 * inv_l2
        contrib = np.where(q <= cut2, np.exp(-0.5 * q), 0.0)
        phi[idx] = np.bincount(pairs["i"], weights=contrib, minlength=idx.size)
        return phi


def anisotropic_kernel_sum(
    X: ArrayLike,
    centers: ArrayLike,
    length_scales_m: tuple[float, float],
    cutoff_sigmas: float = DEFAULT_CUTOFF_SIGMAS,
) -> FloatArray:
    """Reference φ_ker(X) (N,) evaluated densely over all (point, voxel) pairs.

    X: (N, 3) query positions, centers: (V, 3) voxel centres [m, world],
    length_scales_m: (ℓxy, ℓz). Same cut-off rule as :class:`KernelTemplate`;
    O(N·V) memory, meant for ground truth and checks rather than hot paths.
    """
    X = as_points(X, "X", min_rows=0)
    C = as_points(centers, "centers")
    lxy, lz = (float(v) for v in length_scales_m)
    delta = X[:, None, :] - C[None, :, :]
    q = (delta[..., 0] ** 2 + delta[..., 1] ** 2) / lxy**2 + delta[..., 2] ** 2 / lz**2
    return np.where(q <= cutoff_sigmas**2, np.exp(-0.5 * q), 0.0).sum(axis=1)
