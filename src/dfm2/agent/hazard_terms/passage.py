"""Keep-outs the robot can pass: a keep-out radius shrunk to leave a way by its object.

A keep-out sphere of radius R around an object at a rack face closes a 3 m aisle when
R + the robot's width exceeds the free space beside it, and the robot hovers in front
of it until the mission times out — not what "keep R away" means when the robot could
pass the object beside it or over it. :func:`passable_radii` therefore gives each
keep-out the largest radius ≤ R that leaves a free passage of ``passage_m`` (the
robot's width with its safety margin) on at least one side of its object:

* *beside*: along ± the horizontal normal of the reference path at the object (left
  and right of the direction of travel), at the object's centroid height, from the
  object's extent on that side to the first occupied map voxel;
* *over*: from the object's top up to the first occupied voxel above it or the
  planner's ceiling (``max_altitude_m``), whichever is lower.

A keep-out never crowds the goal either (the end of the reference path): r is at most
the distance from the goal to the object's nearest voxel less the passage, so a robot
can settle onto a goal next to a keep-out (with half the passage, a robot above such a
goal could not descend onto it: its shortest descent primitive ends inside the sphere).

The free run on each side is probed every ``step_m`` against the occupancy map
(unknown space counts as free, so a radius can only shrink as the map fills in); the
measured room errs short by at most 1.5 steps.
r = min(R, max(free runs) − passage); a keep-out with r ≤ 0 leaves no room at any
size and is dropped (the object itself is still an obstacle of the map).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from dfm2.agent.hazard_map import InstanceTrack

FloatArray = NDArray[np.float64]


class _Occupancy(Protocol):
    def is_free(self, points: FloatArray, radius_m: float) -> NDArray[np.bool_]: ...


class _Reference(Protocol):
    @property
    def goal_m(self) -> FloatArray: ...

    def closest(self, points: FloatArray) -> tuple[FloatArray, FloatArray]: ...

    def tangent_at(self, s_m: FloatArray) -> FloatArray: ...


def _free_run(
    occupancy: _Occupancy, start_m: FloatArray, dirs: FloatArray, reach_m: float, step_m: float
) -> FloatArray:
    """(D,) free length [m] from ``start_m`` (D, 3) along unit ``dirs`` (D, 3) up to
    ``reach_m``: the distance of the last probe before the first one within half a
    step of an occupied voxel (``reach_m`` when none is)."""
    k = np.arange(1, int(np.ceil(reach_m / step_m)) + 1) * step_m  # (K,)
    probes = start_m[:, None, :] + k[None, :, None] * dirs[:, None, :]  # (D, K, 3)
    free = occupancy.is_free(probes.reshape(-1, 3), 0.5 * step_m).reshape(len(dirs), len(k))
    first = np.where(free.all(axis=1), len(k), np.argmin(free, axis=1))
    return np.where(first == len(k), reach_m, np.concatenate([[0.0], k])[first])


def passable_radii(
    tracks: Sequence[InstanceTrack],
    radii_m: Sequence[float] | float,
    occupancy: _Occupancy,
    reference: _Reference,
    *,
    passage_m: float,
    max_altitude_m: float,
    step_m: float = 0.2,
) -> FloatArray:
    """(T,) keep-out radius [m] per track (module docstring): each ≤ its ``radii_m``,
    0 where no radius leaves ``passage_m`` of free space beside or over the object or
    keeps the goal outside."""
    r = np.broadcast_to(np.asarray(radii_m, dtype=float), (len(tracks),)).copy()
    goal = np.asarray(reference.goal_m, dtype=float).reshape(3)
    for i, tr in enumerate(tracks):  # a handful of instances
        V = np.asarray(tr.centers_m, dtype=float).reshape(-1, 3)
        if not len(V) or r[i] <= 0:
            continue
        c = V.mean(axis=0)
        s, _ = reference.closest(c[None])
        t = np.asarray(reference.tangent_at(s), dtype=float).reshape(3)
        n = np.array([-t[1], t[0], 0.0])
        if np.linalg.norm(n) < 1e-6:  # a vertical stretch of path: any horizontal normal
            n = np.array([1.0, 0.0, 0.0])
        n /= np.linalg.norm(n)
        reach = r[i] + passage_m
        starts, dirs = [], []
        for side in (n, -n):  # from the object's extent on that side, at its height
            edge = float(np.max((V - c) @ side))
            starts.append(c + (edge + step_m) * side)
            dirs.append(side)
        runs = step_m + _free_run(occupancy, np.array(starts), np.array(dirs), reach, step_m)
        top = float(V[:, 2].max())
        over = max(max_altitude_m - top, 0.0)
        if over > step_m:
            start = np.array([[c[0], c[1], top + step_m]])
            up = _free_run(occupancy, start, np.array([[0.0, 0.0, 1.0]]), min(over, reach), step_m)
            over = min(step_m + float(up[0]), over)
        room = max(float(runs.max()), over) - passage_m
        to_goal = float(np.min(np.linalg.norm(V - goal, axis=1))) - passage_m
        r[i] = max(min(r[i], room, to_goal), 0.0)
    return r
