"""The shared voxel kernel φ_ker(x) = Σ_j exp(−½ Q_ℓ(x − c_j)) and its fast evaluation.

Q_ℓ(δ) = (δx² + δy²)/ℓxy² + δz²/ℓz² (paper Eq. 4). Terms with Q_ℓ > cutoff² are
dropped. :class:`KernelTemplate` finds the voxels within the cut-off through a
``scipy.spatial.cKDTree`` built in the anisotropically scaled space where Q_ℓ is a
Euclidean distance, after a bounding-box test, so queries far from a hazard cost
almost nothing. :class:`KernelPairs` serves the shape fit, which evaluates φ_ker
on the same samples for many ℓ: it keeps each pair's squared offsets, so a new ℓ
costs one exp per pair. :func:`anisotropic_kernel_sum` is the dense O(N·V) reference.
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
# KernelPairs evaluates candidate length scales in blocks of at most this many
# (candidate × pair) terms, so a batched grid never allocates more than a few MB.
_BATCH_TERMS_MAX = 1 << 18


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
            # floored beyond the cut-off first: exp is ~30× slower where it underflows
            k = np.exp(-0.5 * np.minimum(q, cut2 + 1.0))
            phi[idx] = np.where(q <= cut2, k, 0.0).sum(axis=1)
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


class KernelPairs:
    """φ_ker and its derivatives in log ℓ at fixed samples, for any (ℓxy, ℓz).

    X: (N, 3) sample positions, C: (V, 3) voxel centres [m, world]. The squared
    horizontal and vertical offsets of every (sample, voxel) pair that lies within
    the cut-off for some ℓ ≤ max_length_scale_m are computed once, so φ_ker at a new
    ℓ is one exp per kept pair and a per-sample sum. Same cut-off rule as
    :class:`KernelTemplate` (terms with Q_ℓ > cutoff² are dropped).
    """

    def __init__(
        self,
        X: FloatArray,
        C: FloatArray,
        max_length_scale_m: float,
        cutoff_sigmas: float = DEFAULT_CUTOFF_SIGMAS,
    ) -> None:
        dxy2 = (X[:, None, 0] - C[None, :, 0]) ** 2 + (X[:, None, 1] - C[None, :, 1]) ** 2
        dz2 = (X[:, None, 2] - C[None, :, 2]) ** 2
        self.n_samples, self._n_voxels = len(X), len(C)
        self._half_cut2 = 0.5 * float(cutoff_sigmas) ** 2
        keep = dxy2 + dz2 <= 2.0 * self._half_cut2 * float(max_length_scale_m) ** 2
        self._hit: NDArray[np.intp] | None = None  # None: every pair kept (dense layout)
        if keep.all():
            self._d2 = np.stack([dxy2.ravel(), dz2.ravel()])  # (2, N·V)
        else:  # pairs in row-major order, so each sample's pairs are contiguous
            self._d2 = np.stack([dxy2[keep], dz2[keep]])  # (2, P)
            self._hit, self._starts = np.unique(np.nonzero(keep)[0], return_index=True)
        self._terms = np.empty((3, self._d2.shape[1]))

    def _per_sample(self, terms: FloatArray, out: FloatArray) -> FloatArray:
        """Sum (M, P) pair terms over each sample's voxels into out (M, N). (einsum, not
        BLAS: OpenBLAS threads on large arrays stall when the cores are busy.)"""
        if self._hit is None:
            np.einsum("mnv->mn", terms.reshape(len(terms), -1, self._n_voxels), out=out)
        else:
            out[:] = 0.0
            if self._hit.size:
                out[:, self._hit] = np.add.reduceat(terms, self._starts, axis=1)
        return out

    def _cut_exp(self, log_k: FloatArray, out: FloatArray) -> FloatArray:
        """exp(log_k) into out, zero where −log_k > cutoff²/2. Inputs are floored just
        beyond the cut-off first: exp is ~30× slower where it underflows."""
        keep = log_k >= -self._half_cut2
        np.exp(np.maximum(log_k, -self._half_cut2 - 1.0, out=log_k), out=out)
        out *= keep
        return out

    def phi(self, log_ls: FloatArray) -> FloatArray:
        """φ_ker (G, N) at G candidate shapes log_ls (G, 2) = (log ℓxy, log ℓz) [log m]."""
        half_inv_l2 = -0.5 * np.exp(-2.0 * np.asarray(log_ls, dtype=float).reshape(-1, 2))
        out = np.empty((len(half_inv_l2), self.n_samples))
        step = max(1, _BATCH_TERMS_MAX // max(self._d2.shape[1], 1))
        for i in range(0, len(half_inv_l2), step):
            log_k = np.einsum("gi,ip->gp", half_inv_l2[i : i + step], self._d2)  # −½ Q_ℓ
            self._per_sample(self._cut_exp(log_k, np.empty_like(log_k)), out[i : i + step])
        return out

    def phi_and_grad(self, log_ls: FloatArray, out: FloatArray | None = None) -> FloatArray:
        """(3, N): φ_ker and ∂φ_ker/∂log ℓxy, ∂φ_ker/∂log ℓz at one shape log_ls (2,),
        written into ``out`` (3, N) when given."""
        inv_l2 = np.exp(-2.0 * np.asarray(log_ls, dtype=float))
        terms = self._terms
        k = self._cut_exp(np.einsum("i,ip->p", -0.5 * inv_l2, self._d2), terms[0])
        np.multiply(k, self._d2, out=terms[1:])  # ∂k/∂log ℓ = k · d²/ℓ², scaled below
        out = self._per_sample(terms, np.empty((3, self.n_samples)) if out is None else out)
        out[1:] *= inv_l2[:, None]
        return out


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
