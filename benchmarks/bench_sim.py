"""Real-time factor of the embedded simulator and the cost of a camera frame, for
both camera backends side by side (issues: embedded simulator; twice the missions
per CPU-second).

Flies 30 s of simulated time through the seed-1 warehouse (the mission aisle,
re-spawning if an episode ends early) with the camera at 240×180 @ 10 Hz and at
the paper's 480×360 @ 10 Hz — each with the ray-casting camera (``raycast``, the
default) and with pybullet's TinyRenderer (``tinyrenderer``, the former path) —
and without a camera, and prints the real-time factor (simulated seconds per wall
second; targets ≥ 10× for raycast at 240×180, ≥ 3× and ≥ 1× for the former ones)
and, beside it, the simulated seconds per CPU second of this process (the same
number on an idle machine; steadier than wall time on a shared one). Then it
renders the camera poses of the 240×180 flight with both backends in this process
and prints the median frame time of each and their ratio (target ≥ 5×).
``--repeats N`` flies each case N times and reports medians. Importing PyFlyt and
the first reset (numba's JIT compilation of PyFlyt's controllers) are timed
separately from a warm reset.

Run:  .venv/bin/python benchmarks/bench_sim.py [--sim-seconds 30] [--repeats 1] [--json]
      [--case camera_off ...]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np
from rich.console import Console
from rich.table import Table

from dfm2.sim.core.cameras import make_camera
from dfm2.sim.core.pybullet_client import quiet_native_output
from dfm2.sim.core.specs import CAMERA_BACKENDS
from dfm2.sim.drone.scenario import Scenario
from dfm2.sim.drone.warehouse import generate
from dfm2.sim.drone.world import DroneWorld
from dfm2.types import VelocityCommand

CASES = (
    "camera_off",
    "raycast_240x180_10hz",
    "tinyrenderer_240x180_10hz",
    "raycast_480x360_10hz",
    "tinyrenderer_480x360_10hz",
)


def _towards_goal(pos: np.ndarray, goal: np.ndarray, speed_mps: float) -> VelocityCommand:
    delta = goal - pos
    dist = float(np.linalg.norm(delta[:2]))
    v = delta[:2] / max(dist, 1e-6) * min(speed_mps, dist)
    return VelocityCommand(float(v[0]), float(v[1]), float(np.clip(delta[2], -0.5, 0.5)), 0.0)


def mission_waypoints(scenario: Scenario) -> list[np.ndarray]:
    """Aisle entry on the centre line of the aisle holding the goal, then the goal."""
    goal = np.asarray(scenario.robot.goal_m, dtype=float)
    aisle = min(scenario.world.aisles, key=lambda a: abs(a.start_m[1] - goal[1]))
    return [np.array([aisle.start_m[0], aisle.start_m[1], goal[2]]), goal]


def flight_rtf(
    world: DroneWorld, scenario: Scenario, sim_seconds: float, poses: list | None = None
) -> dict[str, float]:
    """Fly ``sim_seconds`` of simulated time and return RTF, frames and resets (the
    frames' camera poses are appended to ``poses``)."""
    sim_t, frames, resets, seed = 0.0, 0, 0, 1
    wall0, cpu0 = time.perf_counter(), time.process_time()
    obs = world.reset(scenario, seed=seed)
    waypoints = mission_waypoints(scenario)
    while sim_t < sim_seconds:
        if obs.done:
            seed, resets = seed + 1, resets + 1
            obs = world.reset(scenario, seed=seed)
            waypoints = mission_waypoints(scenario)
        pos = obs.state.position_m
        if len(waypoints) > 1 and np.linalg.norm(waypoints[0][:2] - pos[:2]) < 0.5:
            waypoints.pop(0)
        obs = world.step(_towards_goal(pos, waypoints[0], scenario.robot.max_speed_mps))
        frames += obs.frame is not None
        if obs.frame is not None and poses is not None:
            poses.append(obs.frame.T_world_cam)
        sim_t += 1.0 / world.config.step_hz
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return {
        "rtf": sim_t / wall,
        "cpu_rtf": sim_t / cpu,
        "wall_s": wall,
        "frames": frames,
        "resets": resets,
    }


def frame_times(world: DroneWorld, base: Scenario, poses: list) -> dict[str, float]:
    """Median time [ms] of one 240×180 frame per backend over the same camera poses,
    rendered alternately in this process, and the ratio tinyrenderer / raycast."""
    world.reset(base, seed=1)  # the world's pybullet scene, for both cameras
    spec = replace(base.camera, width_px=240, height_px=180)
    cameras = {b: make_camera(b, world._scene, world._built) for b in CAMERA_BACKENDS}
    ms: dict[str, list[float]] = {b: [] for b in CAMERA_BACKENDS}
    for T in poses:
        for backend, camera in cameras.items():
            t0 = time.process_time()
            camera.capture(spec, T)
            ms[backend].append(1e3 * (time.process_time() - t0))
    out = {f"frame_ms_{b}_240x180": float(np.median(v)) for b, v in ms.items()}
    out["frame_speedup_240x180"] = out["frame_ms_tinyrenderer_240x180"] / max(
        out["frame_ms_raycast_240x180"], 1e-9
    )
    out["frames_timed"] = float(len(poses))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sim-seconds", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=1, help="flights per case (median)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument(
        "--case",
        action="append",
        choices=CASES,
        help="fly only this case (repeatable; default: all three)",
    )
    args = parser.parse_args()

    base = generate(1)
    world = DroneWorld()
    t0 = time.perf_counter()
    with quiet_native_output():
        import PyFlyt.core  # noqa: F401  (timed: imports pybullet, numba, gymnasium)
    import_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    world.reset(base, seed=1)
    first_reset_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    world.reset(base, seed=1)
    warm_reset_s = time.perf_counter() - t0

    results: dict[str, float] = {
        "import_pyflyt_s": import_s,
        "first_reset_incl_numba_jit_s": first_reset_s,
        "warm_reset_s": warm_reset_s,
        "n_bodies": float(len(world.obstacles)),
    }
    cases = {"camera_off": replace(base.camera, rate_hz=1e-3)}
    for w, h in ((240, 180), (480, 360)):
        for backend in CAMERA_BACKENDS:
            camera = replace(base.camera, width_px=w, height_px=h, rate_hz=10.0, backend=backend)
            cases[f"{backend}_{w}x{h}_10hz"] = camera
    cases = {name: cam for name, cam in cases.items() if name in (args.case or CASES)}
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in cases}
    poses: list = []
    for _ in range(max(1, args.repeats)):  # interleaved, so load drift hits every case
        for name, camera in cases.items():
            keep = poses if name == "raycast_240x180_10hz" and not poses else None
            runs[name].append(
                flight_rtf(world, replace(base, camera=camera), args.sim_seconds, keep)
            )
    for name, stats in runs.items():
        results[f"rtf_{name}"] = float(np.median([s["rtf"] for s in stats]))
        results[f"cpu_rtf_{name}"] = float(np.median([s["cpu_rtf"] for s in stats]))
        results[f"frames_{name}"] = stats[0]["frames"]
        results[f"resets_{name}"] = stats[0]["resets"]
    if poses:  # the raycast 240×180 flight ran
        results.update(frame_times(world, base, poses))
    world.close()
    if args.json:
        print(json.dumps(results, indent=2))
        return
    targets = {
        "rtf_raycast_240x180_10hz": 10.0,
        "rtf_tinyrenderer_240x180_10hz": 3.0,
        "rtf_tinyrenderer_480x360_10hz": 1.0,
        "frame_speedup_240x180": 5.0,
    }
    table = Table(
        title=f"dfm2.sim real-time factor ({args.sim_seconds:g} s flights, seed-1 warehouse)"
    )
    for col in ("measure", "value", "target"):
        table.add_column(col, justify="left" if col == "measure" else "right")
    for key, value in results.items():
        target = targets.get(key)
        mark = "" if target is None else (" ok" if value >= target else " MISSED")
        table.add_row(key, f"{value:.3g}", "" if target is None else f">= {target:g}{mark}")
    Console().print(table)


if __name__ == "__main__":
    main()
