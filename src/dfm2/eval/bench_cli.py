"""``dfm2 bench``: one command for every benchmark suite. The options are shared; each
suite (``--suite``) reads them with its own defaults:

* ``warehouse`` — the drone's six methods of Table III (:mod:`dfm2.eval.warehouse.cli`);
* ``corridor`` — the wheeled robot's Table IV (:mod:`dfm2.eval.corridor.cli`).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from dfm2.eval.common.cli import add_executor_options, add_run_options
from dfm2.eval.common.perception import add_perception_option
from dfm2.eval.common.run_config import RunConfig
from dfm2.eval.corridor.cli import run_corridor_cli
from dfm2.eval.warehouse.bench import BenchConfig
from dfm2.eval.warehouse.cli import run_warehouse_cli
from dfm2.sim.core.specs import CAMERA_BACKENDS
from dfm2.sim.core.splits import SPLITS

SUITES: dict[str, Callable[[argparse.Namespace], int]] = {
    "warehouse": run_warehouse_cli,
    "corridor": run_corridor_cli,
}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``dfm2 bench`` to the CLI."""
    p = subparsers.add_parser(
        "bench", help="benchmarks: warehouse (six methods of Table I) or corridor (Table IV)"
    )
    p.add_argument(
        "--suite", choices=tuple(SUITES), default=None, help="default: warehouse, or --config's"
    )
    p.add_argument("--trials", type=int, default=None, help="default 25 (warehouse), 40 (corridor)")
    p.add_argument("--methods", default=None, help="comma-separated names (default: the suite's)")
    p.add_argument("--workers", type=int, default=BenchConfig.workers, help="processes")
    p.add_argument(
        "--split",
        choices=SPLITS,
        default=None,
        help="worlds to run: test (default; the reported results) or tune (development; "
        "docs/bench.md, Protocol)",
    )
    p.add_argument(
        "--first-seed",
        type=int,
        default=None,
        help="seed of trial 0 (default: the split's first, 1 for tune, 100001 for test)",
    )
    p.add_argument("--scenario", default=None, help="fly this scenario file in every trial")
    p.add_argument(
        "--resolution", default=None, help="camera WIDTHxHEIGHT (240x180; corridor 160x120)"
    )
    p.add_argument(
        "--camera-backend",
        choices=CAMERA_BACKENDS,
        default=None,
        help="draw the frames by ray casting (raycast, the default) or with pybullet's "
        "TinyRenderer (tinyrenderer, the reference; docs/simulator.md, Camera)",
    )
    p.add_argument(
        "--library-mode",
        choices=("fresh", "carry"),
        default=None,
        help="carry (default: libraries carry over trials) or fresh (empty every trial)",
    )
    p.add_argument(
        "--cruise-speed",
        type=float,
        default=None,
        help="planner top speed [m/s] of every method (default 1.5; the paper flies ≈ 1)",
    )
    p.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="DIR",
        help="warehouse suite: write each trial's mission as a ROS 2 bag under DIR "
        "(<method>/trial-<k>; docs/rosbag.md)",
    )
    p.add_argument(
        "--rerun",
        type=Path,
        default=None,
        metavar="DIR",
        help="warehouse suite: write each trial as a rerun recording under DIR "
        "(<method>/trial-<k>.rrd; docs/rerun.md)",
    )
    add_perception_option(p, "each agent's own, realistic")
    add_executor_options(p)
    add_run_options(p, "bench")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if args.suite is None:
        args.suite = _saved_suite(args.config) if args.config else "warehouse"
    return SUITES[args.suite](args)


def _saved_suite(path: Path) -> str:
    """The suite a run config file was written by; refused if not by ``dfm2 bench``."""
    command = RunConfig.read(path).command
    suite = command.removeprefix("bench ")
    if suite not in SUITES:
        raise ValueError(f"--config: {path} was written by {command!r}, not by dfm2 bench")
    return suite
