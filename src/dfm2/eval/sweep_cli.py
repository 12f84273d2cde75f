"""``dfm2 sweep SWEEP.toml``: a grid of bench runs over config fields of the agents,
the world generator and the bench (:mod:`dfm2.eval.common.sweep_spec` for the file,
:mod:`dfm2.eval.common.sweep_run` for the folder; docs/bench.md, "Sweeps").

Each suite a sweep can run is one :class:`~dfm2.eval.common.sweep_fields.SweepTarget`
in :func:`sweep_targets`.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from rich.console import Console
from rich.table import Table

from dfm2._files import check_output_dir
from dfm2.eval.common.cli import add_executor_options, executor_settings
from dfm2.eval.common.sweep_fields import SweepTarget
from dfm2.eval.common.sweep_run import run_sweep
from dfm2.eval.common.sweep_spec import read_sweep


def sweep_targets() -> dict[str, SweepTarget]:
    """The suites a sweep file can name (``suite = ...``)."""
    from dfm2.agent import METHODS, method_config
    from dfm2.agent.ground.agent import GROUND_METHODS
    from dfm2.eval.corridor.cli import CORRIDOR_SUITE
    from dfm2.eval.warehouse.cli import WAREHOUSE_SUITE
    from dfm2.sim.drone.warehouse import WarehouseConfig
    from dfm2.sim.ground.corridor_gen import CorridorGenConfig

    return {
        "warehouse": SweepTarget(
            suite=WAREHOUSE_SUITE,
            world_type=WarehouseConfig,
            registry_config=method_config,
            methods=lambda: METHODS,
            bench_fields=("cruise_speed_mps",),
            success_key="survival_pct",
            metrics=(
                ("arrival_time_s", "Arrival T (s)"),
                ("path_length_m", "Path L (m)"),
                ("cum_disturbance_m", "Cum. disturbance D (m)"),
                ("norm_cum_disturbance_cm", "Norm. cum. disturbance (cm)"),
            ),
            figure_metrics=("survival_pct", "cum_disturbance_m"),
        ),
        "corridor": SweepTarget(
            suite=CORRIDOR_SUITE,
            world_type=CorridorGenConfig,
            registry_config=lambda m: GROUND_METHODS.lookup(m, "bench.methods")(),
            methods=lambda: GROUND_METHODS,
            success_key="success_pct",
            metrics=(
                ("inlier_ratio", "Inlier ratio"),
                ("cov_trace", "Cov. trace"),
                ("degradation_time_s", "Degradation time (s)"),
            ),
            figure_metrics=("success_pct", "degradation_time_s"),
        ),
    }


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``dfm2 sweep`` to the CLI."""
    p = subparsers.add_parser(
        "sweep", help="a grid of bench runs over agent, world and bench settings (SWEEP.toml)"
    )
    p.add_argument("file", type=Path, metavar="SWEEP.toml", help="the sweep (docs/bench.md)")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="sweep folder (default runs/sweep-<file name>); run again to resume",
    )
    p.add_argument(
        "--workers", type=int, default=max(1, os.cpu_count() or 1), help="processes / Ray tasks"
    )
    p.add_argument(
        "--limit",
        type=int,
        default=None,
        metavar="N",
        help="run at most N of the cells not finished yet, then stop (run again to go on)",
    )
    p.add_argument(
        "--cells-at-once",
        type=int,
        default=None,
        metavar="N",
        help="cells run at the same time on the workers (default: --workers)",
    )
    p.add_argument("--list", action="store_true", help="print the cells and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_executor_options(p)
    p.set_defaults(func=run_sweep_cli)


def run_sweep_cli(args: argparse.Namespace) -> int:
    """Read the sweep file, run its unfinished cells, print the combined table."""
    run = executor_settings(args, {})
    targets = sweep_targets()
    sweep = read_sweep(args.file, targets, workers=args.workers, **run)
    out = check_output_dir(args.out or Path("runs") / f"sweep-{args.file.stem}", "--out")
    console = Console(stderr=True)
    if args.list:
        for cell in sweep.cells:
            Console().print(cell.name, markup=False, highlight=False)
        return 0
    target = targets[sweep.suite]
    if args.cells_at_once is not None and args.cells_at_once < 1:
        raise ValueError(f"--cells-at-once: must be >= 1, got {args.cells_at_once}")
    done = run_sweep(
        sweep,
        target,
        out,
        console=console,
        limit=args.limit,
        cells_at_once=args.cells_at_once,
        quiet=args.quiet,
    )
    Console().print(_rich_table(done.rows, sweep.swept, target))
    console.print(
        f"sweep folder: {out}  ({len(done.ran)} cells run, {len(done.skipped)} finished "
        f"before, {len(done.left)} left)",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
    return 0


def _rich_table(rows: tuple[dict, ...], swept: tuple[str, ...], target: SweepTarget) -> Table:
    """The combined table in the terminal: per (cell, method) its swept values, success
    and the first metric."""
    key, title = target.metrics[0] if target.metrics else ("", "")
    table = Table(title="Sweep: one row per cell and method (successful trials: mean)")
    for col in (*swept, "method", "success (%)", title):
        table.add_column(col)
    for r in rows:
        shown = [str(r.get(k)) for k in swept]
        table.add_row(
            *shown, r["method"], f"{r[target.success_key]:.1f}", f"{r[f'{key}_mean']:.3f}"
        )
    return table
