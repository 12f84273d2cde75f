"""The agent's cost per control step (issue: the DFM2 agent end to end).

Two figures:

* **planner cycle** — one trajectory-library planning cycle with the default
  library (229 primitives) and 10 learned hazard fields, as in
  ``bench_planner.py`` (target ≥ 100 Hz), with the geometry-only cycle measured in
  the same process as the reference, and the dfm2 cycle of the 3adf762 evaluation
  (``planner_reference.py``) timed beside today's;
* **agent share of wall time** — the ``dfm2`` agent flies the two-fan demo aisle
  (``dfm2 demo``'s scenario: calibration flight, then the mission, camera
  240×180 @ 10 Hz, 20 Hz control). Every control step is timed in two parts: the
  agent's ``act`` (fast loop: encoder, hotspots, maps, hazard term, planner; the
  slow loop's event processing when an event closes) and the world's ``step``
  (physics, wind, rendering). Reported: median and 95th percentile per step of
  each, and the agent's share of the summed wall time, for all steps and for the
  steps that carried a camera frame.

Run:  .venv/bin/python benchmarks/bench_agent.py [--repeats 50] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from bench_planner import measure as measure_planner
from bench_planner import target_text
from dfm2.agent.methods import make_agent
from dfm2.eval.warehouse.demo import demo_scenario_path
from dfm2.eval.warehouse.mission import mission_spec, nominal_copy
from dfm2.sim.drone.scenario_io import load_scenario
from dfm2.sim.drone.world import DroneWorld
from dfm2.sim.perception import bind_simulated_perception


def agent_share(seed: int = 1) -> dict[str, float]:
    """Fly the demo mission with per-step timing of agent.act and world.step."""
    scenario = load_scenario(demo_scenario_path())
    world = DroneWorld()
    agent = make_agent("dfm2")
    act_ms, step_ms, framed = [], [], []
    try:
        obs = world.reset(nominal_copy(scenario), seed=seed)
        bind_simulated_perception(agent, world)
        agent.reset(mission_spec(scenario, 8.0))
        phase = "calibration"
        while True:
            t0 = time.perf_counter()
            cmd = agent.act(obs)
            t1 = time.perf_counter()
            framed.append(obs.frame is not None)
            obs = world.step(cmd)
            t2 = time.perf_counter()
            act_ms.append(1e3 * (t1 - t0))
            step_ms.append(1e3 * (t2 - t1))
            if phase == "calibration" and (agent.calibrated or obs.done):
                obs = world.reset(scenario, seed=seed)
                agent.start_mission(obs)
                phase = "mission"
            elif phase == "mission" and obs.done:
                break
        outcome = world.result.outcome if world.result else "none"
        sim_s = float(obs.t_s)
    finally:
        world.close()
    a, w, f = np.array(act_ms), np.array(step_ms), np.array(framed)
    return {
        "steps": float(len(a)),
        "mission_sim_s": sim_s,
        "outcome_is_goal": float(outcome == "goal"),
        "agent_step_median_ms": float(np.median(a)),
        "agent_step_p95_ms": float(np.percentile(a, 95)),
        "world_step_median_ms": float(np.median(w)),
        "world_step_p95_ms": float(np.percentile(w, 95)),
        "agent_share_pct": 100.0 * a.sum() / (a.sum() + w.sum()),
        "agent_share_frame_steps_pct": 100.0 * a[f].sum() / (a[f].sum() + w[f].sum()),
        "agent_step_frame_median_ms": float(np.median(a[f])),
        "agent_step_no_frame_median_ms": float(np.median(a[~f])),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=50, help="planner cycles timed")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    planner = measure_planner(args.repeats)
    res = {
        "planner_primitives": planner["primitives"],
        "planner_hazard_fields": planner["hazard_fields"],
        "planner_droan_gl_cycle_ms": planner["droan_gl_cycle_ms"],
        "planner_dfm2_cycle_ms": planner["dfm2_cycle_ms"],
        "planner_ref_dfm2_cycle_ms": planner["ref_dfm2_cycle_ms"],
        "planner_dfm2_cycle_speedup": planner["dfm2_cycle_speedup"],
        "planner_same_choice": planner["same_choice"],
        "planner_dfm2_rate_hz": planner["dfm2_rate_hz"],
        "planner_dfm2_vs_droan_gl_ratio": planner["dfm2_cycle_ms"] / planner["droan_gl_cycle_ms"],
        **agent_share(),
    }
    if args.json:
        print(json.dumps(res, indent=2))
        return
    table = Table(title="dfm2 agent benchmark (medians; planner: bench_planner.py set-up)")
    for col in ("measure", "value", "target"):
        table.add_column(col, justify="left" if col == "measure" else "right")
    for key, value in res.items():
        table.add_row(key, f"{value:.4g}", target_text(key.removeprefix("planner_"), value))
    Console().print(table)


if __name__ == "__main__":
    main()
