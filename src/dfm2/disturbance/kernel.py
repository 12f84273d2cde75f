"""The shared voxel kernel φ_ker(x) = Σ_j exp(−½ Q_ℓ(x − c_j)) and its fast evaluation.

Q_ℓ(δ) = (δx² + δy²)/ℓxy² + δz²/ℓz² (paper Eq. 4). Terms with Q_ℓ > cutoff² are
dropped. :class:`KernelTemplate` works in the anisotropically scaled space where Q_ℓ
is a Euclidean distance. Its voxels are split once into compact blocks of at most
``_BLOCK_VOXELS`` (median cuts along the widest axis); a query point meets a block
only inside the block's box grown by the cut-off radius, tested one coordinate
column at a time, so queries far from a hazard cost almost nothing. The pairs that
survive are summed densely (block by block, in chunks); only when they are many
(``_DENSE_PAIRS_MAX``: large voxel sets, where few of them lie within the cut-off)
does a dual-tree ``scipy.spatial.cKDTree`` search find them instead, over chunks of
query points with at most ``_TREE_PAIRS_MAX`` candidate pairs each, so memory stays
bounded (≈ 300 MB for 50 000 voxels × 10 000 points all within reach of each other).
Both give the same values to rounding. :class:`KernelPairs` serves the shape fit, which
evaluates φ_ker on the same samples for many ℓ: it keeps each pair's squared
offsets, so a new ℓ costs one exp per pair. :func:`anisotropic_kernel_sum` is the
dense O(N·V) reference.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from dfm2._checks import as_points

FloatArray = NDArray[np.float64]

DEFAULT_CUTOFF_SIGMAS = 4.0
# Voxels per block of KernelTemplate (each block's box is tested against the points).
_BLOCK_VOXELS = 64
# Up to this many (point × voxel) pairs inside the blocks' boxes the kernel sum is
# evaluated densely (≈ 15 ns a pair), beyond it through the dual-tree search (which
# costs ≈ 8× more per pair it finds, but finds only those within the cut-off).
_DENSE_PAIRS_MAX = 1 << 19
# The dual-tree search meets at most this many candidate (point × voxel) pairs at a
# time (query points taken in chunks), so its pair list (≈ 64 bytes a pair at peak)
# stays within a few hundred MB however many voxels and points there are.
_TREE_PAIRS_MAX = 1 << 22
# exp(−x) stays a normal float (no slow underflow) for x below this.
_EXP_SAFE = 700.0
# Dense evaluation works on (voxel × point) chunks of at most this many pairs, so its
# temporaries stay in the CPU cache (≈ 2× faster than one pass over larger arrays).
_CHUNK_PAIRS = 1 << 15
# KernelPairs evaluates candidate length scales in blocks of at most this many
# (candidate × pair) terms, so a batched grid never allocates more than a few MB.
_BATCH_TERMS_MAX = 1 << 18


def points_in_box(cols: FloatArray, lo: FloatArray, hi: FloatArray) -> NDArray[np.intp]:
    """Indices of the points given as columns cols (3, N) inside the box [lo, hi] (3,)
    (one coordinate row at a time: much faster than a test on (N, 3) rows)."""
    m = cols[0] >= lo[0]
    m &= cols[0] <= hi[0]
    for k in (1, 2):
        m &= cols[k] >= lo[k]
        m &= cols[k] <= hi[k]
    return np.flatnonzero(m)


def _blocks(centers: FloatArray, size: int) -> list[NDArray[np.intp]]:
    """Voxel indices split into compact blocks of at most ``size`` (median cuts along
    the widest axis), in a fixed order."""
    out, todo = [], [np.arange(len(centers))]
    while todo:
        ids = todo.pop()
        if len(ids) <= size:
            out.append(ids)
            continue
        c = centers[ids]
        ids = ids[np.argsort(c[:, int(np.argmax(np.ptp(c, axis=0)))], kind="stable")]
        todo += [ids[len(ids) // 2 :], ids[: len(ids) // 2]]
    return out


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
        lo = self._scaled_centers.min(axis=0) - self._radius
        hi = self._scaled_centers.max(axis=0) + self._radius
        box = np.stack([lo, hi]) / self._scale
        self._support_box = box + np.array([[-1.0], [1.0]]) * 1e-9 * (1.0 + np.abs(box))
        self._support_box.flags.writeable = False
        # Unit space (what the dense sum works in): ½ Q_ℓ = ‖unit δ‖².
        self._unit = self._scale * (np.sqrt(0.5) / self.length_scale_xy_m)
        unit_centers = self.centers_m * self._unit
        r = np.sqrt(0.5) * self.cutoff_sigmas
        self._box = (unit_centers.min(axis=0) - r, unit_centers.max(axis=0) + r)
        # per block: its unit-space centres as columns (3, B), its box grown by r, and
        # whether exp could underflow inside it (½ Q_ℓ up to the box's squared diagonal)
        self._blocks = []
        for ids in _blocks(unit_centers, _BLOCK_VOXELS):
            c = unit_centers[ids]
            lo, hi = c.min(axis=0) - r, c.max(axis=0) + r
            deep = float(np.sum((hi - lo) ** 2)) > _EXP_SAFE
            self._blocks.append((np.ascontiguousarray(c.T), lo, hi, deep))
        self._tree: cKDTree | None = None

    @property
    def length_scales_m(self) -> tuple[float, float]:
        """(ℓxy, ℓz) [m]."""
        return (self.length_scale_xy_m, self.length_scale_z_m)

    @property
    def support_box_m(self) -> FloatArray:
        """(2, 3) [lo, hi] corners [m, world] of a box outside which φ_ker is exactly 0
        (the voxels' box grown by the cut-off, and by a hair for rounding)."""
        return self._support_box

    def moved_to(self, centers_m: FloatArray) -> KernelTemplate:
        """The same kernel shape on other voxel centres."""
        return KernelTemplate(centers_m, self.length_scales_m, self.cutoff_sigmas)

    def __call__(self, X: FloatArray) -> FloatArray:
        """φ_ker (N,) at validated positions X (N, 3) [m, world]."""
        phi = np.zeros(len(X))
        cols = np.ascontiguousarray((X * self._unit).T)  # (3, N) unit-space coordinates
        idx = points_in_box(cols, *self._box)
        if idx.size == 0:
            return phi
        if len(self._blocks) == 1:
            local: list[slice | NDArray[np.intp]] = [slice(None)]  # positions in idx
        else:
            near = cols[:, idx]
            local = [points_in_box(near, lo, hi) for _, lo, hi, _ in self._blocks]
        hits = [idx[rows] for rows in local]
        sizes = [b[0].shape[1] for b in self._blocks]
        pairs = sum(rows.size * n for rows, n in zip(hits, sizes, strict=True))
        if pairs > _DENSE_PAIRS_MAX:
            per_point = np.zeros(idx.size, dtype=np.int64)  # candidate pairs of each point
            for rows, n in zip(local, sizes, strict=True):
                per_point[rows] += n
            for part in _chunks(per_point, _TREE_PAIRS_MAX):
                phi[idx[part]] = self._tree_sum(X[idx[part]] * self._scale)
            return phi
        half_cut2 = 0.5 * self.cutoff_sigmas**2
        for rows, (c, _, _, deep) in zip(hits, self._blocks, strict=True):
            step = max(1, _CHUNK_PAIRS // c.shape[1])
            for a in range(0, rows.size, step):
                r = rows[a : a + step]
                q = np.subtract.outer(c[0], cols[0, r])  # (B, n): ½ Q_ℓ of every pair
                q *= q
                d = np.subtract.outer(c[1], cols[1, r])
                d *= d
                q += d
                np.subtract.outer(c[2], cols[2, r], out=d)
                d *= d
                q += d
                keep = q <= half_cut2
                if deep:  # floored beyond the cut-off: exp is ~30× slower where it underflows
                    np.minimum(q, half_cut2 + 0.5, out=q)
                np.negative(q, out=q)
                np.exp(q, out=q)
                q *= keep
                phi[r] += q.sum(axis=0)
        return phi

    def _tree_sum(self, Xs: FloatArray) -> FloatArray:
        """φ_ker (M,) at scaled positions Xs (M, 3) through the dual-tree search."""
        if self._tree is None:
            self._tree = cKDTree(self._scaled_centers)
        pairs = cKDTree(Xs).sparse_distance_matrix(self._tree, self._radius, output_type="ndarray")
        q = pairs["v"] ** 2 * (1.0 / self.length_scale_xy_m**2)
        contrib = np.where(q <= self.cutoff_sigmas**2, np.exp(-0.5 * q), 0.0)
        return np.bincount(pairs["i"], weights=contrib, minlength=len(Xs))


def _chunks(per_point: NDArray[np.int64], budget: int) -> list[slice]:
    """Consecutive slices of the points whose counts ``per_point`` (M,) sum to at most
    ``budget`` each (a point whose own count exceeds it is a slice alone); one slice
    when the total fits."""
    ends = np.cumsum(per_point)
    out, start = [], 0
    while start < len(ends):
        before = ends[start - 1] if start else 0
        stop = max(int(np.searchsorted(ends, before + budget, side="right")), start + 1)
        out.append(slice(start, stop))
        start = stop
    return out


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
