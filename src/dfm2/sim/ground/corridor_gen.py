"""Seeded corridor missions for the wheeled-robot experiment (paper §VII).

A corridor 2.5 m wide made of ``n_legs`` straight legs joined by 90° turns (left or
right at random, never folding back onto itself), ≈ 20–30 m of centre line. The robot
starts near the first waypoint facing along the first leg and must reach a goal 1 m
before the last waypoint.

Names come from the seed's split (``dfm2.sim.core.splits``).

* **Bedsheets** (textureless: ``texture`` ≤ 0.05, black or white at random) hang on
  the outer wall of at least ``min_sheets`` turns — the wall the robot faces while it
  approaches and turns — from the incoming leg's corner 2.4–3.6 m along the outgoing
  leg, 1.5–2.0 m tall: the paper's "textureless bedsheets near turning regions".
* **Pocket torches** (``n_torches``) stand on the outer side wall (relative to the
  turn it starts with) of a later leg, preferably one that does not start at a
  sheet's turn, at camera height, shining back down the corridor toward the
  approaching robot (0–10° off the wall line toward the centre, beam half-angle
  15–22°, range 8 m): head-on IR exposure.
* **Objects** (fire extinguishers, doors, notice boards, radiators, bins, posters;
  textured) line the walls of every leg away from the turns.
* The first leg carries no sheet or torch (a nominal stretch).

``generate_corridor(seed)`` is deterministic per seed and validates its result
(numbers rounded to 0.1 mm so that files stay readable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from dfm2._checks import check_number_fields
from dfm2.sim.core.specs import ClutterSpec
from dfm2.sim.core.splits import split_of_seed, vocabulary
from dfm2.sim.ground.corridor import (
    CorridorScenario,
    CorridorSpec,
    GroundRobotSpec,
    SurfaceSpec,
    TorchSpec,
    WaypointSpec,
)
from dfm2.sim.ground.corridor_io import corridor_from_dict, corridor_to_dict

SHEET_COLOURS = ((0.03, 0.03, 0.03), (0.95, 0.95, 0.95))  # black or white
# vocabulary kind (sim/core/data/vocabulary.toml), size (along the wall, out of it,
# height), centre height or None (on the floor)
_OBJECTS: tuple[tuple[str, tuple[float, float, float], float | None], ...] = (
    ("cylinder", (0.2, 0.2, 0.6), None),
    ("door-closed", (1.0, 0.06, 2.0), None),
    ("board", (1.2, 0.04, 0.9), 1.4),
    ("radiator", (1.0, 0.12, 0.6), 0.45),
    ("bin", (0.4, 0.35, 0.7), None),
    ("poster", (0.6, 0.02, 0.8), 1.3),
)


@dataclass(frozen=True)
class CorridorGenConfig:
    """Ranges of the generator (lengths in m)."""

    n_legs: tuple[int, int] = (4, 5)
    leg_length_m: tuple[float, float] = (5.0, 7.0)
    width_m: float = 2.5
    min_sheets: int = 2
    sheet_probability: float = 0.6
    n_torches: tuple[int, int] = (1, 2)
    objects_per_leg: tuple[int, int] = (2, 4)
    speed_for_time_limit_mps: float = 0.25

    def __post_init__(self) -> None:
        lo, hi = self.leg_length_m
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"leg_length_m: need finite 0 < min <= max, got {self.leg_length_m}")
        check_number_fields(self, ("width_m", "speed_for_time_limit_mps"), strict=True)
        check_number_fields(self, ("sheet_probability",), high=1)


def _legs(rng: np.random.Generator, cfg: CorridorGenConfig) -> np.ndarray:
    """(K, 2) waypoints of a self-avoiding chain of legs with ±90° turns."""
    for _ in range(200):
        n = int(rng.integers(cfg.n_legs[0], cfg.n_legs[1] + 1))
        heading = 0.0
        pts = [np.zeros(2)]
        for k in range(n):
            if k:
                heading += float(rng.choice([-1.0, 1.0])) * np.pi / 2.0
            length = float(rng.uniform(*cfg.leg_length_m))
            pts.append(pts[-1] + length * np.array([np.cos(heading), np.sin(heading)]))
        P = np.array(pts)
        if _self_avoiding(P, cfg.width_m + 1.5):
            return P - P.min(axis=0) + cfg.width_m  # keep coordinates positive
    raise RuntimeError("corridor generator: no self-avoiding layout found")


def _segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> float:
    """Distance between segments ab and cd (sampled; legs are metres long)."""
    s = np.linspace(0.0, 1.0, 41)[:, None]
    p, q = a + s * (b - a), c + s * (d - c)
    return float(np.min(np.linalg.norm(p[:, None] - q[None], axis=2)))


def _self_avoiding(P: np.ndarray, clearance_m: float) -> bool:
    n = len(P) - 1
    for i in range(n):
        for j in range(i + 2, n):
            if _segment_distance(P[i], P[i + 1], P[j], P[j + 1]) < clearance_m:
                return False
    return True


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _sheet(rng: np.random.Generator, P: np.ndarray, k: int, half: float, split: str) -> SurfaceSpec:
    """A bedsheet on the outer wall of the turn at waypoint k."""
    d_in, d_out = _unit(P[k] - P[k - 1]), _unit(P[k + 1] - P[k])
    rgb = SHEET_COLOURS[int(rng.integers(len(SHEET_COLOURS)))]
    label = vocabulary().draw(rng, "sheet", split)
    length = float(rng.uniform(2.4, 3.6))
    height = float(rng.uniform(1.5, 2.0))
    # the outer wall's face: the line through P[k] + half·d_in, running along d_out,
    # starting at the incoming leg's far edge (P[k] + half·d_in − half·d_out)
    start = P[k] + half * d_in - half * d_out
    c = start + d_out * (length / 2.0) - d_in * 0.011
    return SurfaceSpec(
        label=label,
        center_m=(float(c[0]), float(c[1]), 0.05 + height / 2.0),
        size_m=(length, 0.02, height),
        yaw_rad=float(np.arctan2(d_out[1], d_out[0])),
        texture=float(rng.uniform(0.0, 0.05)),
        rgb=rgb,
    )


def _torch(rng: np.random.Generator, P: np.ndarray, k: int, half: float, split: str) -> TorchSpec:
    """A torch on a side wall of leg k (from P[k] to P[k+1]) shining back along it."""
    d = _unit(P[k + 1] - P[k])
    n = np.array([-d[1], d[0]])
    length = float(np.linalg.norm(P[k + 1] - P[k]))
    # on the outer wall of the turn the leg starts with (left turn → right wall): the
    # side a robot keeping its distance from a sheet in that turn moves away from
    turn = np.cross(P[k] - P[k - 1], d) if k > 0 else rng.choice([-1.0, 1.0])
    side = -1.0 if turn > 0 else 1.0
    s = float(rng.uniform(0.55, 0.8)) * length
    pos = P[k] + s * d + side * (half - 0.1) * n
    off = np.radians(float(rng.uniform(0.0, 10.0)))
    yaw = float(np.arctan2(-d[1], -d[0])) + side * off  # back along the leg, toward the centre
    return TorchSpec(
        position_m=(float(pos[0]), float(pos[1]), float(rng.uniform(0.4, 0.7))),
        yaw_rad=float(np.arctan2(np.sin(yaw), np.cos(yaw))),
        label=vocabulary().draw(rng, "torch", split),
        beam_half_angle_deg=float(rng.uniform(15.0, 22.0)),
        range_m=8.0,
        intensity=float(rng.uniform(0.8, 1.0)),
    )


def _objects(
    rng: np.random.Generator,
    P: np.ndarray,
    k: int,
    half: float,
    count: int,
    busy: list,
    split: str,
) -> list[ClutterSpec]:
    """Up to ``count`` textured objects on the walls of leg k, clear of the turns and of
    each other (``busy``: (leg, side, s0, s1) intervals already taken)."""
    d = _unit(P[k + 1] - P[k])
    n = np.array([-d[1], d[0]])
    length = float(np.linalg.norm(P[k + 1] - P[k]))
    out: list[ClutterSpec] = []
    lo, hi = (0.5 if k == 0 else half + 1.0), length - half - 1.0
    for _ in range(4 * count):
        if len(out) >= count or hi - lo < 1.5:
            break
        kind, size, z = _OBJECTS[int(rng.integers(len(_OBJECTS)))]
        label = vocabulary().draw(rng, kind, split)
        side = float(rng.choice([-1.0, 1.0]))
        s = float(rng.uniform(lo + size[0] / 2.0, hi - size[0] / 2.0))
        span = (s - size[0] / 2.0 - 0.2, s + size[0] / 2.0 + 0.2)
        if any(b[0] == k and b[1] == side and span[0] < b[3] and b[2] < span[1] for b in busy):
            continue
        busy.append((k, side, *span))
        c = P[k] + s * d + side * (half - size[1] / 2.0 - 0.005) * n
        zc = size[2] / 2.0 if z is None else z
        out.append(
            ClutterSpec(
                label=label,
                center_m=(float(c[0]), float(c[1]), float(zc)),
                size_m=size,
                yaw_rad=float(np.arctan2(d[1], d[0])),
            )
        )
    return out


def generate_corridor(seed: int, config: CorridorGenConfig | None = None) -> CorridorScenario:
    """The corridor mission of ``seed`` (integer ≥ 1); see the module docstring. The
    seed's split (:func:`~dfm2.sim.core.splits.split_of_seed`) decides the vocabulary
    every sheet, torch and object is named from."""
    if isinstance(seed, bool) or int(seed) != seed or seed < 1:
        raise ValueError(f"seed: must be an integer >= 1, got {seed!r}")
    split = split_of_seed(int(seed))
    cfg = config or CorridorGenConfig()
    rng = np.random.default_rng(int(seed))
    P = _legs(rng, cfg)
    half = cfg.width_m / 2.0
    turns = list(range(1, len(P) - 1))
    sheets_at = [k for k in turns if rng.random() < cfg.sheet_probability]
    missing = [k for k in turns if k not in sheets_at]
    while len(sheets_at) < min(cfg.min_sheets, len(turns)):
        k = missing.pop(int(rng.integers(len(missing))))
        sheets_at.append(k)
    surfaces = tuple(_sheet(rng, P, k, half, split) for k in sorted(sheets_at))
    n_torch = int(rng.integers(cfg.n_torches[0], cfg.n_torches[1] + 1))
    # legs that do not start at a sheet's turn first: a torch beside a sheet would make
    # one event with two causes
    order = rng.permutation(np.arange(1, len(P) - 1))
    legs = sorted(order, key=lambda k: k in sheets_at)[:n_torch]
    torches = tuple(_torch(rng, P, int(k), half, split) for k in sorted(legs))
    busy: list = []
    objects: list[ClutterSpec] = []
    for k in range(len(P) - 1):
        count = int(rng.integers(cfg.objects_per_leg[0], cfg.objects_per_leg[1] + 1))
        objects += _objects(rng, P, k, half, count, busy, split)
    d0, d1 = _unit(P[1] - P[0]), _unit(P[-1] - P[-2])
    start, goal = P[0] + 0.8 * d0, P[-1] - 1.0 * d1
    corridor = CorridorSpec(
        waypoints=tuple(WaypointSpec((float(x), float(y))) for x, y in P), width_m=cfg.width_m
    )
    length = float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())
    scenario = CorridorScenario(
        name=f"corridor-seed{seed}",
        corridor=corridor,
        robot=GroundRobotSpec(
            start_xy_m=(float(start[0]), float(start[1])),
            goal_xy_m=(float(goal[0]), float(goal[1])),
            start_yaw_rad=float(np.arctan2(d0[1], d0[0])),
        ),
        surfaces=surfaces,
        torches=torches,
        objects=tuple(objects),
        time_limit_s=float(np.ceil(length / cfg.speed_for_time_limit_mps)),
        seed=int(seed),
    )
    return corridor_from_dict(_rounded(corridor_to_dict(scenario)))  # mm: readable files


def _rounded(v: Any) -> Any:
    if isinstance(v, float):
        return round(v, 4)
    if isinstance(v, dict):
        return {k: _rounded(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_rounded(x) for x in v]
    return v


def nominal_corridor(scenario: CorridorScenario) -> CorridorScenario:
    """The same corridor with every surface as textured as the walls and every torch
    off: the anomaly-free world of the calibration run (§III-A)."""
    from dataclasses import replace

    return replace(
        scenario,
        name=f"{scenario.name}-nominal",
        surfaces=tuple(replace(s, texture=1.0) for s in scenario.surfaces),
        torches=tuple(replace(t, intensity=0.0) for t in scenario.torches),
    )
