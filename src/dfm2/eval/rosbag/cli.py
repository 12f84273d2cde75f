"""``dfm2 replay BAG``: what dfm2's slow loop makes of a recorded mission.

Reads the bag (``--topics MAP.toml`` for other topic names), runs the experience
pipeline over it (:mod:`dfm2.eval.rosbag.replay`) and writes a run folder:
``summary.json`` (the report and the agent's full summary), ``config.json``,
``library.db`` (unless ``--library`` names another) and ``signal.png`` (ν(t), θ and
the events); ``--rerun PATH.rrd`` also writes a 3D recording (docs/rerun.md).
``--json`` prints the report, whose ``event_list`` has the same form as ``dfm2 demo
--json``'s.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from rich.console import Console

from dfm2._files import write_text_atomic
from dfm2._text import shown as escape
from dfm2.eval.common.cli import add_run_options, run_folder, run_printer
from dfm2.eval.common.events import event_list
from dfm2.eval.common.perception import add_perception_option, perception_label, with_perception
from dfm2.eval.common.run_config import RunConfig


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``dfm2 replay`` to the CLI."""
    p = subparsers.add_parser(
        "replay",
        help="run the experience pipeline on a recorded mission (ROS 2 bag or ROS 1 .bag)",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("bag", type=Path, help="rosbag2 folder (MCAP or SQLite) or ROS 1 .bag")
    p.add_argument("--topics", type=Path, default=None, help="TOML topic map (docs/rosbag.md)")
    p.add_argument("--method", default="dfm2", help="registered method (default dfm2)")
    p.add_argument("--encoder", default=None, help="registered encoder (default: the method's)")
    p.add_argument("--reasoner", default=None, help="reasoner backend (default: the method's)")
    p.add_argument("--library", type=Path, default=None, help="danger library DB to carry")
    cal = p.add_mutually_exclusive_group()
    cal.add_argument("--theta", type=float, default=None, help="threshold θ [m] to use")
    cal.add_argument(
        "--calibrate-s", type=float, default=None, help="calibrate θ on the log's first S s"
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figure")
    p.add_argument(
        "--rerun",
        type=Path,
        default=None,
        metavar="PATH.rrd",
        help="also write a 3D recording of the replay for the rerun viewer (docs/rerun.md)",
    )
    add_perception_option(p, "the method's own, realistic")
    add_run_options(p, "replay")
    p.set_defaults(func=_run_cli)


def _run_cli(args: argparse.Namespace) -> int:
    if args.config is not None:
        raise ValueError("--config: not supported by replay yet; give the options again")
    out = run_folder(args.out, "replay")
    console = Console(stderr=args.json)
    report = run_replay(args, out, None if args.json else console)
    if args.json:
        print(json.dumps(report, indent=2))
    return 0


def _agent_config(args: argparse.Namespace) -> Any:
    from dfm2.agent import method_config
    from dfm2.agent.methods import METHODS
    from dfm2.perception import EncoderConfig

    if args.method not in METHODS:
        raise ValueError(f"--method: unknown {args.method!r}; known: {sorted(METHODS)}")
    config = method_config(args.method, library_mode="carry")
    if args.encoder is not None:
        config = replace(config, encoder=EncoderConfig(args.encoder))
    if args.reasoner is not None:
        config = replace(config, reasoner=replace(config.reasoner, name=args.reasoner))
    if config.encoder.name == "sim-perception":
        config = with_perception(config, args.perception, args.method)
    elif args.perception is not None:
        raise ValueError(f"--perception: only for --encoder sim-perception, not {args.encoder!r}")
    return config


def run_replay(args: argparse.Namespace, out: Path, console: Console | None) -> dict[str, Any]:
    """Replay ``args.bag`` into the run folder ``out``; the report."""
    from dfm2.eval.common.mission import sqlite_library
    from dfm2.eval.common.rerun_log import RerunRecording, check_new_recording
    from dfm2.eval.rosbag.read import load_topic_map, read_mission_log
    from dfm2.eval.rosbag.replay import log_calibration, replay_log

    config = _agent_config(args)
    if args.rerun is not None:
        check_new_recording(args.rerun)  # before the work, not after it
    conventions = load_topic_map(args.topics) if args.topics is not None else None
    t0 = time.perf_counter()
    log = read_mission_log(args.bag, conventions)
    calibration = log_calibration(log, args.theta, args.calibrate_s)
    out.mkdir(parents=True, exist_ok=True)
    lib_path = args.library or out / "library.db"
    encoder, library = sqlite_library(config, lib_path)
    show = run_printer(
        console,
        "replay",
        f"{escape(str(args.bag))}, {len(log.t_s)} states, {len(log.frames)} frames over "
        f"{log.t_s[-1] - log.t_s[0]:.1f} s; method {escape(args.method)}, perception "
        f"{escape(perception_label(config))}, θ {calibration.threshold:.3f} m",
    )
    for note in log.notes:
        show(f"  note: {escape(note)}")
    viz = None if args.rerun is None else RerunRecording(args.rerun)
    try:
        on_step = None if viz is None else viz.on_step
        result = replay_log(log, config, calibration, library, encoder, on_step)
        if viz is not None:
            viz.finish(result.summary)
    finally:
        if viz is not None:
            viz.close()
    wall_s = time.perf_counter() - t0
    summary = result.summary
    report = {
        "bag": str(args.bag),
        "duration_s": float(log.t_s[-1] - log.t_s[0]),
        "frames": len(log.frames),
        "theta_m": result.theta_m,
        "events": len(summary.get("events", [])),
        "event_list": event_list(summary),
        "library_entries": len(summary.get("library", [])),
        "library": None if library is None else str(lib_path),
        "notes": list(log.notes),
        "rerun": None if args.rerun is None else str(args.rerun),
        "wall_time_s": wall_s,
        "real_time_factor": float(log.t_s[-1] - log.t_s[0]) / max(wall_s, 1e-9),
    }
    skip = ("func", "json", "out", "config")
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    settings = {k: v for k, v in settings.items() if k not in skip}
    RunConfig("replay", settings, {args.method: config.to_dict()}).write(out)
    doc = {"report": report, "agent": summary}
    write_text_atomic(out / "summary.json", json.dumps(doc, indent=2))
    if not args.no_figures:
        from dfm2.eval.common.figures import plot_signal

        figure = plot_signal(out / "signal.png", result, summary)
        report["figures"] = [str(figure)]
    if library is not None:
        library.close()
    for ev in report["event_list"]:
        show(
            f"  event {ev['onset_s']:.2f}–{ev['offset_s']:.2f} s, peak ν {ev['peak_nu_m']:.2f} m"
            f", cause {escape(str(ev['cause']))}"
        )
    show(f"run folder: {escape(str(out))}")
    return report
