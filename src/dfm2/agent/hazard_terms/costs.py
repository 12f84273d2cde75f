"""The cost builders the hazard terms share (:mod:`dfm2.agent.hazard_terms.builtin`).

* :func:`field_cost` — :class:`~dfm2.planning.FieldHazardCost` over fitted fields.
* :func:`sphere_cost` — keep-out spheres around each track's *voxels* (not their
  centroids): the union of spheres is the object dilated by R, so a large object
  keeps R of clearance all round, as the paper's "spheres of fixed radius around
  matched hazard voxels". The voxels are thinned to one per ``cell_m`` cube first
  (bounded cost; the union moves by at most cell·√3/2).
* :func:`gaussian_cost` — one Gaussian per track at its voxels' centroid.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from dfm2.agent.hazard_map import InstanceTrack
from dfm2.disturbance import VoxelKernelField
from dfm2.planning import FieldHazardCost, GaussianHazardCost, HazardCost, SphereKeepOutCost

FloatArray = NDArray[np.float64]


def thin_points(points_m: FloatArray, cell_m: float) -> FloatArray:
    """(M, 3) one representative (the mean) per occupied ``cell_m`` cube of (N, 3)
    points [m]; vectorised with one ``np.unique``."""
    P = np.asarray(points_m, dtype=float).reshape(-1, 3)
    if len(P) == 0:
        return P
    keys = np.floor(P / float(cell_m)).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inv, P)
    return sums / counts[:, None]


def field_cost(fields: Sequence[VoxelKernelField], kappa: float) -> HazardCost | None:
    """dfm2's term over the given fitted fields (None when there are none); they
    model tracking error, a displacement, so the planner keeps room for the push."""
    return FieldHazardCost(list(fields), kappa=kappa, displaces=True) if fields else None


def sphere_cost(
    tracks: Sequence[InstanceTrack], radii_m: Sequence[float] | float, cell_m: float
) -> HazardCost | None:
    """Keep-out spheres around each track's thinned voxels; ``radii_m`` is one radius
    for all or one per track (None when there is nothing to avoid)."""
    if not tracks:
        return None
    r = np.broadcast_to(np.asarray(radii_m, dtype=float), (len(tracks),))
    centers, radii = [], []
    for tr, rad in zip(tracks, r, strict=True):  # a handful of instances
        c = thin_points(tr.centers_m, cell_m)
        centers.append(c)
        radii.append(np.full(len(c), rad))
    return SphereKeepOutCost(np.concatenate(centers), np.concatenate(radii))


def gaussian_cost(
    tracks: Sequence[InstanceTrack], sigmas_m: Sequence[float], weights: Sequence[float]
) -> HazardCost | None:
    """One Gaussian per track at its centroid with the given σ and peak weight."""
    if not tracks:
        return None
    centers = np.stack([tr.centroid_m for tr in tracks])
    return GaussianHazardCost(centers, np.asarray(sigmas_m, float), np.asarray(weights, float))
