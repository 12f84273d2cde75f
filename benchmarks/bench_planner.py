"""Cycle time of the trajectory-library planner (issue: planning / DROAN-GL; issue 21).

One planning cycle = roll out the whole primitive library (default 229 primitives ×
21 samples), query the obstacle distance of every sample, project every sample on
the reference and evaluate the hazard term, then choose. Measured in a 40 m aisle
between two shelf walls with ~20 k occupied voxels in a real
:class:`dfm2.mapping.OccupancyMap` (filled from rays, its KD tree warm), for

  * ``droan-gl``: geometry only;
  * ``dfm2``: plus a :class:`FieldHazardCost` over 10 learned disturbance fields
    (a field fitted on the synthetic fan's passes, transferred to 10 places beside
    the path) — target median ≤ 10 ms (≥ 100 Hz);
  * ``pro-active-avoid``: plus 10 keep-out spheres;

the dfm2 cycle 0.55 m from a shelf (where few samples can skip their distance
query), and the split of the dfm2 cycle into its parts — the obstacle clearance
both as the planner computes it (Lipschitz-pruned) and as one brute-force query of
every sample.

Every cycle and part is also timed for the planner's evaluation as it was at
commit 3adf762 (``planner_reference.py``: ``ref_*``), interleaved call by call with
today's so both see the same machine load; ``*_speedup`` = ref / today.
``same_choice`` is 1 when both chose the same primitive with totals equal to 1e-9
in every set-up.

Run:  .venv/bin/python benchmarks/bench_planner.py [--repeats 50] [--json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np
from rich.console import Console
from rich.table import Table

from dfm2.disturbance import VoxelKernelField
from dfm2.eval.characterise.synthetic import SyntheticFanConfig, sample_passes
from dfm2.mapping import OccupancyMap
from dfm2.planning import (
    FieldHazardCost,
    PlanningScene,
    ReferencePath,
    SphereKeepOutCost,
    TrajectoryLibraryPlanner,
)
from dfm2.planning.clearance import sample_clearance
from dfm2.types import RobotState
from planner_reference import (
    ReferenceObstacles,
    ReferencePlanner,
    reference_closest,
    reference_hazard,
    reference_sample_clearance,
)

Z_M = 1.5


def median_time_s(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn`` over ``repeats`` calls after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def paired_median_s(
    fn: Callable[[], object], ref: Callable[[], object], repeats: int
) -> tuple[float, float]:
    """Median wall times of ``fn`` and ``ref``, called alternately ``repeats`` times
    each after one warm-up call each (so both see the same machine load)."""
    fn(), ref()
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for f, out in ((fn, times[0]), (ref, times[1])):
            t0 = time.perf_counter()
            f()
            out.append(time.perf_counter() - t0)
    return float(np.median(times[0])), float(np.median(times[1]))


def shelf_map(voxel_m: float = 0.2) -> OccupancyMap:
    """Two shelf walls along x ∈ [0, 40] m at |y| ∈ [2.0, 2.8] m, z ∈ [0, 2.6] m
    (20 800 occupied 0.2 m voxels)."""
    xs = np.arange(0.0, 40.0, voxel_m) + voxel_m / 2
    ys = np.arange(2.0, 2.8, voxel_m) + voxel_m / 2
    zs = np.arange(0.0, 2.6, voxel_m) + voxel_m / 2
    X, Y, Z = np.meshgrid(xs, np.r_[ys, -ys], zs, indexing="ij")
    ends = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    occ = OccupancyMap()
    for x0 in (5.0, 20.0, 35.0):  # a few vantage points so every voxel is hit once
        near = np.abs(ends[:, 0] - x0) <= 7.5
        occ.integrate_rays(np.array([x0, 0.0, Z_M]), ends[near])
    return occ


def ten_fields(rng: np.random.Generator) -> list[VoxelKernelField]:
    data = sample_passes(SyntheticFanConfig(), rng)
    base = VoxelKernelField().fit(data.centers_m, data.X_m, data.d)
    local = data.centers_m - data.centers_m.mean(axis=0)
    out = []
    for i in range(10):
        where = np.array([4.0 + 3.5 * i, rng.choice([-1.5, 1.5]), Z_M])
        out.append(base.transfer(local + where))
    return out


def measure(repeats: int) -> dict[str, float]:
    """Median cycle times [ms] of the planner set-ups in the module docstring, today's
    and (``ref_*``) the 3adf762 evaluation's."""
    rng = np.random.default_rng(0)
    occ = shelf_map()
    fields = ten_fields(rng)
    dfm2_cost = FieldHazardCost(fields, kappa=1.0, displaces=True)  # as the agent builds it
    spheres = SphereKeepOutCost(np.array([f.centers_.mean(axis=0) for f in fields]), 1.5)
    reference = ReferencePath([[0.0, 0.0, Z_M], [40.0, 0.0, Z_M]])
    planner, ref_planner = TrajectoryLibraryPlanner(), ReferencePlanner()
    state = RobotState(
        np.array([10.0, 0.2, Z_M]), np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3)
    )
    near_shelf = RobotState(  # 0.55 m from the shelf face, heading along the aisle
        np.array([10.0, 1.45, Z_M]), np.array([1.0, 0.3, 0.0]), np.zeros(3), np.zeros(3)
    )
    P = planner.library.n_primitives
    T = len(planner.library.times_s)
    occ.distance_to_nearest(state.position_m)  # build the KD tree once (map unchanged)
    ref_occ = ReferenceObstacles(occ)  # the same map, queried as at 3adf762
    res: dict[str, float] = {
        "primitives": float(P),
        "samples_per_primitive": float(T),
        "occupied_voxels": float(len(occ.occupied_centers())),
        "hazard_fields": float(len(fields)),
    }
    setups = {
        "droan_gl_cycle": (state, None),
        "dfm2_cycle": (state, dfm2_cost),
        "pro_active_avoid_cycle": (state, spheres),
        "dfm2_near_shelf_cycle": (near_shelf, dfm2_cost),
    }
    same = True
    for name, (st, hazard) in setups.items():
        scene = PlanningScene(reference, occ, hazard)
        ref_scene = PlanningScene(reference, ref_occ, reference_hazard(hazard))  # type: ignore[arg-type]
        new, old = planner.plan(st, 0.0, scene), ref_planner.plan(st, 0.0, ref_scene)
        same &= (
            new is not None
            and old is not None
            and new.primitive_index == old.primitive_index
            and bool(np.isclose(new.costs["total"], old.costs["total"], rtol=1e-9, atol=0.0))
        )
        t_new, t_ref = paired_median_s(
            lambda st=st, sc=scene: planner.plan(st, 0.0, sc),
            lambda st=st, sc=ref_scene: ref_planner.plan(st, 0.0, sc),
            repeats,
        )
        res[f"{name}_ms"], res[f"ref_{name}_ms"] = t_new * 1e3, t_ref * 1e3
        res[f"{name}_speedup"] = t_ref / t_new
    res["same_choice"] = float(same)
    rollout = planner.library.rollout(state.position_m, state.velocity_mps, 0.0)
    pts = rollout.positions_m[:, 1:]
    ref_cost = reference_hazard(dfm2_cost)
    res["part_rollout_ms"] = (
        median_time_s(
            lambda: planner.library.rollout(state.position_m, state.velocity_mps, 0.0), repeats
        )
        * 1e3
    )
    parts = {
        "clearance_pruned": (
            lambda: sample_clearance(pts, state.position_m, occ, 0.4),
            lambda: reference_sample_clearance(pts, state.position_m, ref_occ, 0.4),
        ),
        "field_cost": (lambda: dfm2_cost.cost(pts), lambda: ref_cost.cost(pts)),  # type: ignore[attr-defined]
    }
    for name, (fn, ref) in parts.items():
        t_new, t_ref = paired_median_s(fn, ref, repeats)
        res[f"part_{name}_ms"], res[f"ref_part_{name}_ms"] = t_new * 1e3, t_ref * 1e3
    res["part_clearance_bruteforce_ms"] = (
        median_time_s(lambda: occ.distance_to_nearest(pts.reshape(-1, 3)), repeats) * 1e3
    )
    t_new, t_ref = paired_median_s(
        lambda: reference.closest(pts), lambda: reference_closest(reference, pts), repeats
    )
    res["part_reference_ms"], res["ref_part_reference_ms"] = t_new * 1e3, t_ref * 1e3
    res["dfm2_rate_hz"] = 1e3 / res["dfm2_cycle_ms"]
    return res


TARGETS = {
    "dfm2_cycle_ms": ("<=", 10.0),
    "dfm2_rate_hz": (">=", 100.0),
    "primitives": (">=", 100),
    "same_choice": (">=", 1.0),
}


def target_text(key: str, value: float) -> str:
    """ "<= 20 ok" / ">= 50 MISSED" for a measure with a target, else ""."""
    if key not in TARGETS:
        return ""
    op, bound = TARGETS[key]
    ok = value <= bound if op == "<=" else value >= bound
    return f"{op} {bound:g} {'ok' if ok else 'MISSED'}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    res = measure(args.repeats)
    if args.json:
        print(json.dumps(res, indent=2))
        return
    table = Table(title=f"dfm2.planning benchmark (medians of {args.repeats})")
    for col in ("measure", "value", "target"):
        table.add_column(col, justify="left" if col == "measure" else "right")
    for key, value in res.items():
        table.add_row(key, f"{value:.4g}", target_text(key, value))
    Console().print(table)


if __name__ == "__main__":
    main()
