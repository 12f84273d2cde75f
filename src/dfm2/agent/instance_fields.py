"""Transferred disturbance fields per hazard instance, and their online refinement.

Each :class:`~dfm2.agent.hazard_map.InstanceTrack` of a library entry with a fitted
field gets that field transferred to its own voxels (same shape, same intensity
posterior, §IV-D "transferable behaviours"). The transferred field is cached per
track and rebuilt only when the track's voxels change or the entry's field does.

The settings are the agent's :class:`~dfm2.agent.stage_configs.TransferConfig`.

A re-identified instance (not the object the entry was learned on in this mission)
gets the field with ``instance_spread`` (:class:`~dfm2.disturbance.VoxelKernelField`):
its predictive std allows the object to be that much stronger or weaker than the
one met before; with ``complete_partial_views`` an instance with fewer mapped voxels
than the entry's cause gets ``voxel_weight`` = cause voxels / instance voxels: until the
robot has seen as much of it as of the object it learned from, it is assumed to be at
least that large (a fan seen edge-on from 6 m is a sliver of ~12 voxels and would
otherwise predict a fifth of its push until the robot is next to it). Only tracks of
at least ``complete_min_voxels`` are completed, by at most ``max_voxel_weight``: a
3-voxel blob at the foot of a rack (a decoy's corner, floor smear) weighted up to a
whole fan stopped the robot 0.5 m above its goal for 35 s (measured).

Online learning (``online_learning``): while the robot flies within ``online_radius_m``
of an instance, each
(x_obs, ν) sample is fed to that instance's field with ``partial_fit`` (the planner
sees the sharper posterior at once) and kept as *pending*. Write-back folds the
pending samples into the library entry's posterior — the statistics (ΦᵀΦ, Φᵀd, Σd²,
N) are shared by all instances of an entry because the shape is, so the instance's
φ values can be added to the entry's sums exactly — and clears them; the tracks of
that entry are then rebuilt from the updated entry. Write-back happens every
``online_writeback_samples`` pending samples of an entry and at the end of a mission.

A sample within ``online_sample_spacing_m`` of the instance's previous one is skipped: ν
samples 7.5 cm apart (1.5 m/s at 20 Hz), or hundreds taken while hovering in one
spot, are not independent observations of a field that varies over ℓ ≈ 0.5–1.5 m,
and counted as such they swamp the event the entry was fitted on (measured: the
amplitude A of a fan entry halved over the first five missions of a carried
benchmark chain, in which the robot passed its fans safely above the jets).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dfm2.agent.hazard_map import InstanceTrack
from dfm2.agent.stage_configs import TransferConfig
from dfm2.disturbance import FieldParams, IntensityPosterior, VoxelKernelField
from dfm2.library import DangerLibrary

FloatArray = NDArray[np.float64]


@dataclass
class _Cached:
    version: int
    params: FieldParams
    field: VoxelKernelField
    pending_x: list[FloatArray] = field(default_factory=list)
    pending_d: list[float] = field(default_factory=list)
    last_x: FloatArray | None = None


def add_samples(
    params: FieldParams, phi: FloatArray, d: FloatArray, centers: FloatArray
) -> FieldParams:
    """``params`` with observations d (N,) at template values φ (N,) added to its
    posterior statistics; mean, covariance and noise are re-solved on ``centers``."""
    post = IntensityPosterior(
        np.array(params.gram, dtype=float),
        np.array(params.moment, dtype=float),
        params.sum_sq,
        params.n_samples,
    )
    post.add(np.asarray(phi, dtype=float), np.asarray(d, dtype=float))
    raw = dataclasses.replace(
        params,
        gram=tuple(tuple(float(v) for v in row) for row in post.gram),  # type: ignore[arg-type]
        moment=(float(post.moment[0]), float(post.moment[1])),
        sum_sq=float(post.sum_sq),
        n_samples=int(post.n),
    )
    return VoxelKernelField.from_params(raw, centers).to_params()


class InstanceFields:
    """Cache of transferred fields per track plus online samples (module docstring)."""

    def __init__(self, library: DangerLibrary, config: TransferConfig | None = None) -> None:
        self.library = library
        self.config = TransferConfig() if config is None else config
        self.reset()

    def reset(self) -> None:
        """Forget every cached field (a new mission; pending samples must be written
        back first, see :meth:`write_back`)."""
        self._cache: dict[int, _Cached] = {}
        self._track_entry: dict[int, str] = {}
        self.online_samples = 0
        self.writebacks = 0

    def fields_for(self, tracks: list[InstanceTrack]) -> list[VoxelKernelField]:
        """One fitted field per track whose entry has a field (cached)."""
        ids = self.library.entry_ids
        out = []
        for tr in tracks:
            if tr.entry_index >= len(ids):
                continue
            entry = self.library.get(ids[tr.entry_index])
            if entry.field is None:
                continue
            self._track_entry[tr.track_id] = entry.entry_id
            c = self._cache.get(tr.track_id)
            spread, weight = self._transfer_settings(tr, entry.n_voxels)
            if (
                c is None
                or c.version != tr.version
                or c.params is not entry.field
                or (c.field.instance_spread, c.field.voxel_weight) != (spread, weight)
            ):
                f = VoxelKernelField.from_params(entry.field, tr.centers_m, spread, weight)
                pend_x = [] if c is None else c.pending_x
                pend_d = [] if c is None else c.pending_d
                if pend_x:  # samples not yet written back stay in this instance's field
                    f.partial_fit(np.array(pend_x), np.array(pend_d))
                c = _Cached(tr.version, entry.field, f, pend_x, pend_d)
                self._cache[tr.track_id] = c
            out.append(c.field)
        return out

    def _transfer_settings(self, track: InstanceTrack, cause_voxels: int) -> tuple[float, float]:
        """(instance_spread, voxel_weight) of ``track``'s field: the learned field for
        the object it was learned on (seeded), the cautious one for any other."""
        if track.seeded:
            return 0.0, 1.0
        cfg, weight = self.config, 1.0
        if cfg.complete_partial_views and track.n_voxels >= cfg.complete_min_voxels:
            weight = min(max(1.0, cause_voxels / track.n_voxels), cfg.max_voxel_weight)
        return cfg.instance_spread, weight

    def observe(self, x_m: FloatArray, nu: float, tracks: list[InstanceTrack]) -> bool:
        """Feed one (x, ν) sample to the nearest instance within ``online_radius_m`` (if
        online learning is on and it has a field); returns whether it was used."""
        cfg = self.config
        if not cfg.online_learning or not tracks:
            return False
        d = [float(np.linalg.norm(tr.centroid_m - x_m)) for tr in tracks]
        tr = tracks[int(np.argmin(d))]
        c = self._cache.get(tr.track_id)
        if min(d) > cfg.online_radius_m or c is None or c.version != tr.version:
            return False
        x = np.asarray(x_m, dtype=float)
        if c.last_x is not None and np.linalg.norm(x - c.last_x) < cfg.online_sample_spacing_m:
            return False
        c.last_x = x.copy()
        c.field.partial_fit(x[None], np.array([float(nu)]))
        c.pending_x.append(x.copy())
        c.pending_d.append(float(nu))
        self.online_samples += 1
        entry_id = self._track_entry[tr.track_id]
        n = sum(
            len(cc.pending_d)
            for tid, cc in self._cache.items()
            if self._track_entry.get(tid) == entry_id
        )
        if n >= cfg.online_writeback_samples:
            self.write_back(entry_id)
        return True

    def write_back(self, entry_id: str | None = None) -> int:
        """Fold pending samples into the library entries (all, or one); returns how
        many samples were written. Entries removed meanwhile are skipped."""
        written = 0
        by_entry: dict[str, list[_Cached]] = {}
        for tid, c in self._cache.items():
            eid = self._track_entry.get(tid)
            if c.pending_d and eid is not None and (entry_id is None or eid == entry_id):
                by_entry.setdefault(eid, []).append(c)
        for eid, cached in by_entry.items():
            if eid not in self.library:
                continue
            entry = self.library.get(eid)
            if entry.field is None or entry.n_voxels == 0:
                continue
            phi = np.concatenate([c.field.kernel_features(np.array(c.pending_x)) for c in cached])
            d = np.concatenate([np.array(c.pending_d) for c in cached])
            new = add_samples(entry.field, phi, d, entry.cause_centers_m)
            self.library.update(eid, field=new, increment_encounter=False)
            for c in cached:
                c.pending_x, c.pending_d = [], []
            written += len(d)
            self.writebacks += 1
        return written
