"""Keep-outs shrink to stay passable beside or over their object, and never cover the
goal (agent/hazard_terms/passage.py)."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.agent.hazard_map import InstanceTrack
from dfm2.agent.hazard_terms.passage import passable_radii
from dfm2.planning import ReferencePath


class Boxes:
    """Occupancy stand-in: axis-aligned occupied boxes (lo, hi) [m]."""

    def __init__(self, *boxes: tuple[tuple[float, float, float], tuple[float, float, float]]):
        self.boxes = [(np.array(lo, float), np.array(hi, float)) for lo, hi in boxes]

    def is_free(self, points: np.ndarray, radius_m: float) -> np.ndarray:
        P = np.asarray(points, float).reshape(-1, 3)
        free = np.ones(len(P), bool)
        for lo, hi in self.boxes:
            gap = np.linalg.norm(np.maximum(np.maximum(lo - P, P - hi), 0.0), axis=1)
            free &= gap > radius_m
        return free


def _track(lo, hi) -> InstanceTrack:
    g = np.stack(
        np.meshgrid(*(np.arange(a, b + 1e-9, 0.2) for a, b in zip(lo, hi, strict=True))), -1
    )
    return InstanceTrack(1, 0, g.reshape(-1, 3), 0.8, 0.0, 0.0)


AISLE = ReferencePath([[0.0, 5.0, 1.5], [30.0, 5.0, 1.5]])  # along +x at y = 5
RACKS = ((0.0, 2.5, 0.0), (30.0, 3.5, 4.0)), ((0.0, 6.5, 0.0), (30.0, 7.5, 4.0))
FAN = _track((11.6, 3.6, 1.0), (12.4, 3.8, 2.0))  # on the left rack face, 1 m tall
PASSAGE = 0.8


def _radii(occ, tracks, r, **kw):
    kw.setdefault("max_altitude_m", 4.5)
    return passable_radii(tracks, r, occ, AISLE, passage_m=PASSAGE, **kw)


def test_a_radius_with_room_beside_is_kept() -> None:
    assert _radii(Boxes(*RACKS), [FAN], 1.5)[0] == pytest.approx(1.5)


def test_a_radius_that_would_close_the_aisle_shrinks_to_leave_the_robots_width() -> None:
    # beside: 6.5 - 3.8 = 2.7 m of free space; over: 4.5 - 2.0 = 2.5 m up to the ceiling
    (r,) = _radii(Boxes(*RACKS), [FAN], 3.0)
    assert 2.7 - PASSAGE - 0.3 - 1e-9 <= r <= 2.7 - PASSAGE + 1e-9
    # what is left beside the sphere is the robot's width at least
    assert 6.5 - (3.8 + r) >= PASSAGE - 1e-9


def test_over_counts_when_beside_is_blocked_and_nothing_passes_when_both_are() -> None:
    wide_fan = _track((11.6, 3.6, 1.0), (12.4, 6.2, 2.0))  # fills the aisle to 6.2
    (r,) = _radii(Boxes(*RACKS), [wide_fan], 2.0)
    assert 0.0 < r <= 4.5 - 2.0 - PASSAGE + 1e-9  # the way over, under the ceiling
    (low,) = _radii(Boxes(*RACKS), [wide_fan], 2.0, max_altitude_m=2.5)
    assert low == 0.0  # no room over, none beside: no keep-out at all


def test_a_keep_out_never_covers_the_goal() -> None:
    at_goal = _track((29.4, 3.6, 1.0), (29.8, 3.8, 2.0))
    (r,) = _radii(Boxes(*RACKS), [at_goal], 2.5)
    nearest = np.min(np.linalg.norm(at_goal.centers_m - AISLE.goal_m, axis=1))
    assert r == pytest.approx(nearest - PASSAGE)


def test_unknown_space_is_free_so_an_unseen_aisle_keeps_the_full_radius() -> None:
    assert _radii(Boxes(), [FAN], 2.5)[0] == pytest.approx(2.5)
