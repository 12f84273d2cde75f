"""``dfm2 demo``: the mission of Fig. 1 — pushed once by a fan, not fooled twice.

One aisle, two floor fans of different size and orientation amid labelled clutter
(``dfm2/sim/drone/data/demo_two_fans.toml``). The quadrotor calibrates θ on a hazard-free
copy of the aisle, then flies it with the full DFM2 agent: the first fan pushes it
off its plan, the breach becomes an event, the event is narrated and attributed
(offline reasoner by default), localised on the fan's voxels, characterised by a
:class:`~dfm2.disturbance.VoxelKernelField` and stored in the danger library. The
fast loop then recognises the second fan on sight, the planner routes around its
transferred field, and the second encounter disturbs the robot far less.

The run folder (``runs/demo-<time>/``) holds ``config.json`` (resolved agent and
demo settings), ``library.db`` (the danger library, unless ``--library`` names
another file), ``summary.json`` and the figures ``trajectory.png`` (top-down
trajectory over the map with the learned field as a heatmap) and ``signal.png``
(ν(t) with θ and the events). ``--library FILE`` carries the library across
missions: a second mission with it is not fooled at the first fan either.
"""

from __future__ import annotations

import argparse
import json
import time
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from dfm2._files import write_text_atomic
from dfm2._text import printable, shown
from dfm2.eval.common.cli import add_run_options, parse_resolution, run_folder, run_printer
from dfm2.eval.common.events import event_list
from dfm2.eval.common.mission import sqlite_library
from dfm2.eval.common.perception import (
    add_perception_option,
    perception_label,
    with_perception,
)
from dfm2.eval.common.run_config import RunConfig
from dfm2.eval.common.suite import at_resolution
from dfm2.eval.warehouse.mission import MissionRecord

DEMO_SCENARIO = "demo_two_fans.toml"
ENCOUNTER_RADIUS_M = 3.0  # ν within this horizontal distance of a hazard is its encounter


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``dfm2 demo`` to the CLI."""
    p = subparsers.add_parser(
        "demo",
        help="fly the two-fan aisle: learn a fan at the first, avoid the second",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML (default: demo)")
    p.add_argument("--seed", type=int, default=None, help="simulation seed (>= 1; default 1)")
    p.add_argument("--method", default=None, help="registered method (default dfm2)")
    p.add_argument("--library", type=Path, default=None, help="danger library DB to carry")
    p.add_argument("--resolution", default=None, help="camera WIDTHxHEIGHT (default 240x180)")
    p.add_argument(
        "--calibration-s", type=float, default=None, help="calibration flight [s] (default 8)"
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="BAG",
        help="also write the mission as a ROS 2 bag (rosbag2 folder, MCAP; docs/rosbag.md)",
    )
    p.add_argument(
        "--rerun",
        type=Path,
        default=None,
        metavar="PATH.rrd",
        help="also write a 3D recording of the mission for the rerun viewer (docs/rerun.md)",
    )
    add_perception_option(p, "the method's own, realistic")
    add_run_options(p, "demo")
    p.set_defaults(func=_run_cli)


def demo_scenario_path() -> Path:
    """The packaged two-fan demo scenario."""
    return Path(str(resources.files("dfm2.sim.drone") / "data" / DEMO_SCENARIO))


DEFAULTS = {"scenario": None, "seed": 1, "method": "dfm2", "resolution": "240x180"}
MAX_CALIBRATION_S = 600.0  # --calibration-s at most: a ten-minute nominal flight
_SAVED_DEFAULTS = {**DEFAULTS, "calibration_s": 8.0, "library": None, "perception": None}


def _run_cli(args: argparse.Namespace) -> int:
    saved = RunConfig.read(args.config, "demo") if args.config else None
    old = saved.settings if saved is not None else {}
    for key, default in _SAVED_DEFAULTS.items():
        if getattr(args, key) is None:
            value = old.get(key, default)
            if key == "resolution" and isinstance(value, list):
                value = "x".join(str(v) for v in value)
            setattr(args, key, Path(value) if key in ("scenario", "library") and value else value)
    if args.seed < 1:
        raise ValueError(f"--seed: must be >= 1 (PyFlyt treats 0 as none), got {args.seed}")
    if not 0 < args.calibration_s <= MAX_CALIBRATION_S:  # NaN too
        raise ValueError(
            f"--calibration-s: must be in (0, {MAX_CALIBRATION_S:g}] s (the limit, "
            f"MAX_CALIBRATION_S), got {args.calibration_s}"
        )
    out = run_folder(args.out, "demo")
    console = Console(stderr=args.json)
    result = run_mission_demo(
        scenario_path=args.scenario,
        seed=args.seed,
        method=args.method,
        library_path=args.library,
        resolution=parse_resolution(args.resolution),
        calibration_s=args.calibration_s,
        out_dir=out,
        figures=not args.no_figures,
        record_path=args.record,
        rerun_path=args.rerun,
        console=None if args.json else console,
        agent_config=saved.agents.get(args.method) if saved is not None else None,
        perception=args.perception,
    )
    if args.json:
        print(json.dumps(result["report"], indent=2))
    return 0


def run_mission_demo(
    *,
    scenario_path: Path | None = None,
    seed: int = 1,
    method: str = "dfm2",
    library_path: Path | None = None,
    resolution: tuple[int, int] = (240, 180),
    calibration_s: float = 8.0,
    out_dir: Path,
    figures: bool = True,
    console: Console | None = None,
    agent_config: dict[str, Any] | None = None,
    perception: str | None = None,
    record_path: Path | None = None,
    rerun_path: Path | None = None,
) -> dict[str, Any]:
    """Fly the demo mission; returns ``{"report", "summary", "record"}`` and writes
    the run folder (module docstring). ``agent_config``: a saved agent config
    (``AgentConfig.to_dict()``) to fly instead of the registered ``method``'s;
    ``perception``: the simulated perception preset (None: the config's own);
    ``record_path``: a ROS 2 bag to write the mission to, ``rerun_path``: a rerun
    ``.rrd`` recording of it (docs/rerun.md; neither may exist)."""
    from dfm2.agent.methods import METHODS
    from dfm2.eval.warehouse.mission import MissionOutputs, fly_mission
    from dfm2.sim.drone.scenario_io import load_scenario
    from dfm2.sim.drone.world import DroneWorld

    if method not in METHODS and agent_config is None:
        raise ValueError(f"--method: unknown {method!r}; known: {sorted(METHODS)}")
    path = scenario_path or demo_scenario_path()
    scenario = load_scenario(path)
    scenario = at_resolution(scenario, resolution)
    out_dir.mkdir(parents=True, exist_ok=True)
    lib_path = library_path or out_dir / "library.db"
    config = with_perception(_demo_agent_config(method, agent_config), perception, method)
    agent, library = _agent_with_library(config, lib_path)
    run_printer(
        console,
        "demo",
        f"{shown(scenario.name)} ({shown(path)}), method {shown(method)}, seed {seed}, "
        f"perception {shown(perception_label(config))}, "
        f"library {shown(lib_path)} ({len(library)} entries before the mission)",
    )
    world = DroneWorld()
    t0 = time.perf_counter()
    try:  # the recordings refuse an existing path before flying
        with MissionOutputs(record_path, rerun_path, world.scene_truth) as outputs:
            record = fly_mission(
                world, agent, scenario, seed, calibration_s, on_step=outputs.on_step
            )
            summary = agent.summary()
            outputs.finish(summary)
        fields = agent.hazard_fields() if hasattr(agent, "hazard_fields") else []
    finally:
        world.close()
    wall_s = time.perf_counter() - t0
    report = mission_report(scenario, record, summary, wall_s)
    report.update(scenario=str(path), seed=seed, method=method, library=str(lib_path))
    if outputs.recorder is not None:
        counts = dict(outputs.recorder.counts)
        report["recording"] = {"path": str(record_path), "messages": counts}
    if rerun_path is not None:
        report["rerun"] = str(rerun_path)
    settings = {
        "scenario": str(path),
        "seed": seed,
        "method": method,
        "resolution": list(resolution),
        "calibration_s": calibration_s,
        "library": str(lib_path),
        "perception": perception,
        "record": None if record_path is None else str(record_path),
        "rerun": None if rerun_path is None else str(rerun_path),
    }
    RunConfig("demo", settings, {method: config.to_dict()}).write(out_dir)
    write_text_atomic(
        out_dir / "summary.json", json.dumps({"report": report, "agent": summary}, indent=2)
    )
    if figures:
        from dfm2.eval.common.figures import plot_signal
        from dfm2.eval.warehouse.demo_figures import plot_trajectory

        report["figures"] = [
            str(plot_trajectory(out_dir / "trajectory.png", scenario, record, fields)),
            str(plot_signal(out_dir / "signal.png", record, summary)),
        ]
    if library_path is None:
        report["library_db"] = str(lib_path)
    library.close()
    if console is not None:
        print_timeline(console, report, summary)
        console.print(f"run folder: {shown(out_dir)}")
    return {"report": report, "summary": summary, "record": record}


def _demo_agent_config(method: str, saved: dict[str, Any] | None) -> Any:
    """The resolved agent config of the demo: the saved one or the registered method's,
    its library carried (the demo's library is a file)."""
    from dfm2.agent import AgentConfig, method_config

    base = AgentConfig.from_dict(saved) if saved is not None else method_config(method)
    return base.with_overrides(library_mode="carry")


def _agent_with_library(config: Any, lib_path: Path) -> tuple[Any, Any]:
    """The agent with a SQLite-backed library at ``lib_path`` (created if absent)."""
    from dfm2.agent import ExperienceAgent

    encoder, library = sqlite_library(config, lib_path)
    if library is None:
        agent = ExperienceAgent(config)
        return agent, agent.library
    return ExperienceAgent(config, encoder=encoder, library=library), library


def mission_report(
    scenario: Any, record: MissionRecord, summary: dict[str, Any], wall_s: float
) -> dict[str, Any]:
    """The demo's JSON summary: outcome, θ, per-hazard encounter peaks, events,
    library and the first/second encounter peak ν (hazards in the order the
    robot reached them)."""
    active = [h for h in scenario.hazards if h.strength_mps > 0]
    encounters = []
    for h in active:
        near = record.nearest_approach_index(h.position_m[:2])
        encounters.append(
            {
                "label": h.label,
                "kind": h.kind,
                "position_m": list(h.position_m),
                "size_m": h.size_m,
                "reached_at_s": float(record.t_s[near]),
                "closest_m": float(
                    np.linalg.norm(record.position_m[near, :2] - np.asarray(h.position_m[:2]))
                ),
                "peak_nu": record.peak_nu_near(h.position_m[:2], ENCOUNTER_RADIUS_M),
            }
        )
    encounters.sort(key=lambda e: e["reached_at_s"])
    # a hazard the robot never came near (it crashed before) has no encounter peak
    peaks = [e["peak_nu"] for e in encounters if e["closest_m"] < ENCOUNTER_RADIUS_M]
    res = record.result
    return {
        "outcome": res.outcome,
        "crash_label": res.crash_label,
        "duration_s": res.duration_s,
        "path_length_m": res.path_length_m,
        "cum_disturbance_m": record.cum_disturbance_m,
        "theta_m": summary.get("theta_m"),
        "encounters": encounters,
        "first_encounter_peak_nu": peaks[0] if peaks else None,
        "second_encounter_peak_nu": peaks[1] if len(peaks) > 1 else None,
        "second_to_first_ratio": peaks[1] / peaks[0] if len(peaks) > 1 and peaks[0] else None,
        "events": len(summary.get("events", [])),
        "event_list": event_list(summary),
        "library_entries": len(summary.get("library", [])),
        "reidentified": summary.get("reidentified", {}).get("count", 0),
        "wall_time_s": wall_s,
    }


def print_timeline(console: Console, report: dict[str, Any], summary: dict[str, Any]) -> None:
    """The readable rich timeline of the mission."""
    theta = summary.get("theta_m")
    cal = summary.get("calibration") or {}
    if theta is not None:
        console.print(
            f"[cyan]calibration[/cyan]  θ = {theta:.3f} m from the nominal flight"
            + (f" (noise floor median {cal['median']:.3f} m)" if "median" in cal else "")
        )
    for ev in summary.get("events", []):
        console.print(
            f"[yellow]t = {ev['onset_s']:5.1f} s[/yellow]  event {ev['index']}: ν > θ until "
            f"{ev['offset_s']:.1f} s, peak ν {ev['peak_nu']:.2f} m",
            markup=True,
        )
        if "narration" in ev:
            console.print(f"    narration: {printable(ev['narration'])}", markup=False, style="dim")
        causes = (ev.get("attribution") or {}).get("causes", [])
        if causes:
            ranked = ", ".join(f"{c['description']} ({c['confidence']:.2f})" for c in causes[:3])
            console.print(f"    ranked causes: {printable(ranked)}", markup=False)
        fit = ev.get("fit")
        if fit:
            console.print(
                f"    field: ℓxy {fit['length_scale_xy_m']:.2f} m, ℓz {fit['length_scale_z_m']:.2f}"
                f" m, A {fit['A']:.3f} ± {fit['std_A']:.3f}, b {fit['b']:.3f}, σn "
                f"{fit['noise_std']:.3f} m ({fit['n_samples']} samples, {fit.get('mode', '')} fit)",
                markup=False,
            )
        if "ready_at_s" in ev:
            console.print(f"    in the library at t = {ev['ready_at_s']:.1f} s", markup=False)
        for key in ("skipped", "failure"):
            if key in ev:
                console.print(f"    {key}: {printable(ev[key])}", markup=False)
    names = {e["entry_id"]: e["description"] for e in summary.get("library", [])}
    for inst in summary.get("reidentified", {}).get("instances", []):
        c = inst.get("centroid_m", [np.nan] * 3)
        console.print(
            f"[green]t = {inst['first_seen_s']:5.1f} s[/green]  recognised "
            f"'{shown(names.get(inst.get('entry_id'), inst.get('entry_id')))}' on sight at "
            f"({c[0]:.1f}, {c[1]:.1f}, {c[2]:.1f}) m; the planner routes around its field"
        )
    for i, e in enumerate(report["encounters"]):
        console.print(
            f"encounter {i + 1}: {printable(e['label'])} at x = {e['position_m'][0]:.1f} m, "
            f"closest {e['closest_m']:.2f} m, peak ν {e['peak_nu']:.2f} m",
            markup=False,
        )
    ratio = report.get("second_to_first_ratio")
    console.print(
        f"[bold]{report['outcome']}[/bold] in {report['duration_s']:.1f} s, "
        f"path {report['path_length_m']:.1f} m, cumulative disturbance "
        f"{report['cum_disturbance_m']:.2f} m"
        + (f"; second/first encounter peak ν = {ratio:.2f}" if ratio is not None else "")
    )
