"""``dfm2 bench``: the warehouse benchmark of Table III from the command line
(``--suite corridor``: the wheeled-robot benchmark of Table IV, :mod:`dfm2.eval.corridor.cli`)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from dfm2.eval.warehouse.bench import (
    DEFAULT_METHODS,
    BenchConfig,
    mean_std,
    run_bench,
    summarise,
    write_run,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``dfm2 bench`` to the CLI."""
    p = subparsers.add_parser(
        "bench", help="benchmarks: warehouse (six methods of Table I) or corridor (Table IV)"
    )
    p.add_argument("--suite", choices=("warehouse", "corridor"), default="warehouse")
    p.add_argument("--trials", type=int, default=None, help="default 25 (warehouse), 40 (corridor)")
    p.add_argument("--methods", default=None, help="comma-separated names (default: the suite's)")
    p.add_argument("--workers", type=int, default=BenchConfig.workers, help="processes")
    p.add_argument("--first-seed", type=int, default=1, help="seed of trial 0 (>= 1)")
    p.add_argument("--scenario", default=None, help="fly this scenario file in every trial")
    p.add_argument(
        "--resolution", default=None, help="camera WIDTHxHEIGHT (240x180; corridor 160x120)"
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
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/bench-<time>)")
    p.add_argument("--json", action="store_true", help="print only the JSON summary")
    p.set_defaults(func=_run)


def parse_resolution(text: str) -> tuple[int, int]:
    """``"240x180"`` → (240, 180); a clear error naming ``--resolution`` otherwise."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(
            f"--resolution: expected WIDTHxHEIGHT like 240x180, got {text!r}"
        ) from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise ValueError(f"--resolution: sizes must be in [16, 4096], got {text!r}")
    return w, h


def _run(args: argparse.Namespace) -> int:
    from dfm2.agent.methods import METHODS

    if args.suite == "corridor":
        from dfm2.eval.corridor.cli import run_corridor_cli

        if args.cruise_speed is not None:
            raise ValueError("--cruise-speed: only the warehouse suite takes it")
        return run_corridor_cli(args)
    defaults = {"trials": 25, "methods": ",".join(DEFAULT_METHODS), "resolution": "240x180"}
    for key, value in {**defaults, "library_mode": "carry"}.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"--methods: unknown {unknown}; known: {sorted(METHODS)}")
    config = BenchConfig(
        trials=args.trials,
        methods=methods,
        first_seed=args.first_seed,
        workers=args.workers,
        resolution=parse_resolution(args.resolution),
        scenario_file=args.scenario,
        library_mode=args.library_mode,
        cruise_speed_mps=args.cruise_speed,
    )
    console = Console(stderr=True)
    t0 = time.perf_counter()
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console, disable=args.json) as progress:
        task = progress.add_task("trials", total=config.trials * len(methods))
        results = run_bench(config, progress=lambda r: progress.advance(task))
    summary = summarise(results, config, time.perf_counter() - t0)
    out = args.out or Path("runs") / time.strftime("bench-%Y%m%d-%H%M%S")
    write_run(out, results, summary)
    if args.json:
        print(json.dumps({k: v for k, v in summary.items() if k != "config"}, indent=2))
        return 0
    table = Table(
        title=f"Warehouse benchmark: {config.trials} trials (successful trials: mean ± std)"
    )
    for col in (
        "Method",
        "Arrival T (s)",
        "Path L (m)",
        "Survival (%)",
        "Cum. dist. (m)",
        "Norm. cum. dist. (cm)",
    ):
        table.add_column(col, justify="left" if col == "Method" else "right")
    for m, s in summary["methods"].items():
        table.add_row(
            m,
            mean_std(s, "arrival_time_s"),
            mean_std(s, "path_length_m"),
            f"{s['survival_pct']:.1f}",
            mean_std(s, "cum_disturbance_m"),
            mean_std(s, "norm_cum_disturbance_cm"),
        )
    Console().print(table)
    errors = sum(s["errors"] for s in summary["methods"].values())
    console.print(
        f"run folder: {out}  (wall {summary['wall_time_s']:.0f} s"
        + (f", {errors} trial errors — see trials.json)" if errors else ")")
    )
    return 0
