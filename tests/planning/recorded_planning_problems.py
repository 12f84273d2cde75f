"""Planning problems built deterministically from seeds, and what the planner chose.

Each seed gives one trajectory-library planning problem in a shelf aisle (a real
:class:`~dfm2.mapping.OccupancyMap` filled from rays, or known boxes, or nothing):
a robot near a shelf or in the open, a straight or bent reference, and one of the
hazard terms the methods use (learned fields beside or on the path, keep-out
spheres soft or hard, Gaussian costs, their sums, a relaxed field). A few seeds
also fly a short closed loop through :meth:`TrajectoryLibraryPlanner.step`, so
the commitment checks (``_must_switch``) are covered too.

``tests/planning/data/recorded_choices.json`` holds what the planner decided on
these problems at commit 3adf762 (before the planner was made faster); the test
``test_planning_recorded_choices.py`` checks that today's planner decides the
same. Regenerate only on purpose (a change meant to alter decisions):

    PYTHONPATH=src python tests/planning/recorded_planning_problems.py
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dfm2.disturbance import FieldParams, VoxelKernelField
from dfm2.mapping import OccupancyMap
from dfm2.planning import (
    BoxObstacles,
    FieldHazardCost,
    GaussianHazardCost,
    HazardCost,
    PlanningScene,
    ReferencePath,
    RelaxedCost,
    SphereKeepOutCost,
    SumCost,
    TrajectoryLibraryPlanner,
)
from dfm2.types import RobotState

DATA_PATH = Path(__file__).resolve().parent / "data" / "recorded_choices.json"
N_PROBLEMS = 48
LOOP_SEEDS = (3, 4, 11, 17, 26, 34, 44)  # seeds that also fly a closed loop
LOOP_TICKS, LOOP_DT_S = 24, 0.1
VOXEL_M = 0.2
HAZARD_KINDS = ("none", "field", "field", "field", "spheres", "gaussian", "sum", "relaxed")
TERMS = ("deviation", "progress", "smoothness", "hazard", "squeeze", "total")


@dataclass
class Problem:
    """One planning problem: the robot's state and what it plans in."""

    state: RobotState
    scene: PlanningScene
    clearance_limit_m: float  # min(collision envelope, clearance of the start)


def _state(p: np.ndarray, v: np.ndarray, yaw: float = 0.0) -> RobotState:
    return RobotState(
        np.asarray(p, float), np.asarray(v, float), np.array([0, 0, yaw]), np.zeros(3)
    )


def _aisle_map(rng: np.random.Generator, half_width_m: float, length_m: float) -> OccupancyMap:
    """Two shelf walls 0.8 m deep beside |y| = half_width_m and a few pillars,
    integrated from rays as a robot would map them."""
    xs = np.arange(0.0, length_m, VOXEL_M) + VOXEL_M / 2
    ys = np.arange(half_width_m, half_width_m + 0.8, VOXEL_M) + VOXEL_M / 2
    zs = np.arange(0.0, 2.6, VOXEL_M) + VOXEL_M / 2
    X, Y, Z = np.meshgrid(xs, np.r_[ys, -ys], zs, indexing="ij")
    ends = [np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)]
    for _ in range(int(rng.integers(0, 3))):  # pillars 0.4 m square in the aisle
        cx, cy = rng.uniform(4.0, length_m - 2.0), rng.uniform(-0.6, 0.6) * half_width_m
        px, py, pz = np.meshgrid([cx - 0.1, cx + 0.1], [cy - 0.1, cy + 0.1], zs, indexing="ij")
        ends.append(np.stack([px.ravel(), py.ravel(), pz.ravel()], axis=1))
    pts = np.concatenate(ends)
    occ = OccupancyMap()
    for x0 in np.arange(2.5, length_m, 5.0):
        near = np.abs(pts[:, 0] - x0) <= 3.0
        occ.integrate_rays(np.array([x0, 0.0, 1.5]), pts[near])
    return occ


def _field(rng: np.random.Generator, where_m: np.ndarray) -> VoxelKernelField:
    """A fitted field around ``where_m`` from explicit sufficient statistics (so the
    problem does not depend on the shape fit)."""
    lxy, lz = rng.uniform(0.3, 1.2), rng.uniform(0.2, 0.9)
    a, b, noise = rng.uniform(0.05, 0.6), rng.uniform(0.0, 0.05), rng.uniform(0.005, 0.05)
    n = int(rng.integers(3, 200))
    phi = rng.uniform(0.0, 2.5, n) * (rng.random(n) < rng.uniform(0.2, 1.0))
    d = a * phi + b + noise * rng.standard_normal(n)
    params = FieldParams(
        length_scale_xy_m=lxy,
        length_scale_z_m=lz,
        weight_mean=(a, b),
        weight_cov=((0.0, 0.0), (0.0, 0.0)),  # not read: the posterior is solved again
        noise_var=noise**2,
        n_samples=n,
        gram=((float(phi @ phi), float(phi.sum())), (float(phi.sum()), float(n))),
        moment=(float(phi @ d), float(d.sum())),
        sum_sq=float(d @ d),
    )
    shape = rng.choice(["blob", "column", "line"])
    k = int(rng.integers(1, 30))
    if shape == "blob":
        local = rng.normal(0.0, 0.3, (k, 3))
    elif shape == "column":
        local = np.c_[rng.normal(0.0, 0.1, (k, 2)), rng.uniform(-1.0, 1.0, k)]
    else:
        local = np.c_[rng.uniform(-1.5, 1.5, k), rng.normal(0.0, 0.1, (k, 2))]
    return VoxelKernelField.from_params(
        params,
        where_m + local,
        instance_spread=float(rng.choice([0.0, 0.0, 0.3])),
        voxel_weight=float(rng.choice([1.0, 1.0, 1.7])),
    )


def _hazard_places(
    rng: np.random.Generator, robot_m: np.ndarray, m: int, y_max: float
) -> np.ndarray:
    """(m, 3) places ahead of the robot, beside or on the path."""
    x = robot_m[0] + rng.uniform(-1.0, 6.0, m)
    y = rng.choice([-1.0, 1.0], m) * rng.uniform(0.0, y_max, m)
    z = rng.uniform(0.8, 2.5, m)
    return np.c_[x, y, z]


def _hazard(
    kind: str, rng: np.random.Generator, robot_m: np.ndarray, y_max: float
) -> HazardCost | None:
    if kind == "none":
        return None
    if kind in ("field", "sum", "relaxed"):
        places = _hazard_places(rng, robot_m, int(rng.integers(1, 11)), y_max)
        fields = [_field(rng, c) for c in places]
        kappa = float(rng.choice([0.0, 1.0, 2.0]))
        field = FieldHazardCost(
            fields, kappa, baseline=bool(rng.random() < 0.85), displaces=bool(rng.random() < 0.8)
        )
        if kind == "field":
            return field
        if kind == "relaxed":
            return RelaxedCost(field, float(rng.uniform(0.1, 0.9)))
        spheres = SphereKeepOutCost(
            _hazard_places(rng, robot_m, 2, y_max), rng.uniform(0.5, 1.5, 2)
        )
        return SumCost([field, spheres], [1.0, float(rng.uniform(0.5, 1.5))])
    places = _hazard_places(rng, robot_m, int(rng.integers(1, 6)), y_max)
    if kind == "spheres":
        inside = float(rng.choice([100.0, np.inf]))
        if rng.random() < 0.5:  # a sphere appeared around the robot
            places[0] = robot_m + rng.normal(0.0, 0.3, 3)
        return SphereKeepOutCost(places, rng.choice([1.5, 2.5], len(places)), inside)
    return GaussianHazardCost(
        places, rng.uniform(0.4, 1.5, len(places)), rng.uniform(0.2, 2.0, len(places))
    )


def _reference(rng: np.random.Generator, z_m: float, length_m: float) -> ReferencePath:
    kind = rng.integers(0, 3)
    if kind == 0:  # straight along the aisle
        return ReferencePath([[0.0, 0.0, z_m], [length_m, 0.0, z_m]])
    if kind == 1:  # a corner into the cross aisle at the far end
        return ReferencePath(
            [[0.0, 0.0, z_m], [length_m - 3.0, 0.0, z_m], [length_m - 3.0, 8.0, z_m]]
        )
    dz = rng.uniform(-0.6, 0.6)  # off centre and climbing
    y0 = rng.uniform(-0.5, 0.5)
    return ReferencePath([[0.0, y0, z_m], [length_m / 2, -y0, z_m + dz], [length_m, 0.0, z_m]])


def build_problem(seed: int) -> Problem:
    """The planning problem of ``seed`` (deterministic)."""
    rng = np.random.default_rng([21, seed])
    half_width, length = rng.uniform(1.6, 2.6), 20.0
    world = rng.choice(["map", "map", "map", "boxes", "none"])
    if world == "map":
        obstacles: Any = _aisle_map(rng, half_width, length)
    elif world == "boxes":
        lo = [[0.0, half_width, 0.0], [0.0, -half_width - 0.8, 0.0]]
        hi = [[length, half_width + 0.8, 2.6], [length, -half_width, 2.6]]
        obstacles = BoxObstacles(lo, hi)
    else:
        obstacles = None
    z = rng.uniform(1.0, 2.2)
    near = rng.random() < 0.5  # beside a shelf face (0.25 .. 1.2 m from it)
    y = rng.choice([-1.0, 1.0]) * (
        half_width - rng.uniform(0.25, 1.2) if near else rng.uniform(0, 0.6)
    )
    p = np.array([rng.uniform(3.0, 12.0), y, z + rng.uniform(-0.3, 0.3)])
    speed, heading = rng.uniform(0.0, 1.6), rng.normal(0.0, 0.4)
    v = speed * np.array([np.cos(heading), np.sin(heading), 0.0]) + [0, 0, rng.normal(0, 0.2)]
    hazard = _hazard(HAZARD_KINDS[seed % len(HAZARD_KINDS)], rng, p, half_width)
    scene = PlanningScene(_reference(rng, z, length), obstacles, hazard)
    limit = TrajectoryLibraryPlanner().config
    envelope = limit.robot_radius_m + limit.safety_margin_m
    d0 = np.inf if obstacles is None else float(obstacles.distance_to_nearest(p[None])[0])
    return Problem(_state(p, v, heading), scene, min(envelope, d0))


def plan_record(problem: Problem) -> dict[str, Any]:
    """What a fresh planner decides on ``problem``: status, primitive and its costs,
    how many primitives fail each constraint, the five cheapest feasible ones as
    [index, total], and clearances only up to the collision limit (above it the
    planner reports a lower bound)."""
    planner = TrajectoryLibraryPlanner()
    plan = planner.plan(problem.state, 0.0, problem.scene)
    costs = planner.last_costs
    assert costs is not None
    ranked = np.argsort(np.where(costs.feasible, costs.total, np.inf), kind="stable")
    ranked = ranked[costs.feasible[ranked]][:5]
    limit = problem.clearance_limit_m
    out: dict[str, Any] = {
        "status": planner.last_status,
        "n_feasible": int(costs.feasible.sum()),
        "n_collision": int(costs.collision.sum()),
        "n_altitude": int(costs.altitude.sum()),
        "n_forbidden": int(costs.forbidden.sum()),
        "best5": [[int(i), float(costs.total[i])] for i in ranked],
        "clearance_sum_m": float(np.minimum(costs.min_clearance_m, limit).sum()),
    }
    if plan is not None:
        out["index"] = plan.primitive_index
        out["name"] = plan.primitive_name
        out.update({t: plan.costs[t] for t in TERMS})
        out["min_clearance_m"] = min(plan.costs["min_clearance_m"], limit)
    return out


def loop_record(problem: Problem) -> list[list[Any]]:
    """Fly ``LOOP_TICKS`` control ticks through ``step`` (the robot moves exactly as
    commanded); every committed plan as [tick, primitive index, total cost]."""
    planner = TrajectoryLibraryPlanner()
    st, out, last = problem.state, [], None
    for k in range(LOOP_TICKS):
        cmd = planner.step(st, k * LOOP_DT_S, problem.scene)
        c = planner.committed
        if c is not None and c is not last:
            out.append([k, c.primitive_index, c.costs.get("total", 0.0)])
            last = c
        u = cmd.as_array()
        yaw = st.yaw_rad + u[3] * LOOP_DT_S
        st = _state(st.position_m + u[:3] * LOOP_DT_S, u[:3], yaw)
    return out


def record_all() -> dict[str, Any]:
    """Every seed's records (the content of ``DATA_PATH``)."""
    problems = {}
    for seed in range(N_PROBLEMS):
        problem = build_problem(seed)
        rec = plan_record(problem)
        if seed in LOOP_SEEDS:
            rec["loop"] = loop_record(problem)
        problems[str(seed)] = rec
    return {"recorded_at": "3adf762", "problems": problems}


def main() -> None:
    DATA_PATH.parent.mkdir(parents=True, exist_ok=True)
    DATA_PATH.write_text(json.dumps(record_all(), indent=1) + "\n")
    print(f"wrote {DATA_PATH}")


if __name__ == "__main__":
    main()
