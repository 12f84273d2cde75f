"""``dfm2 bench --suite corridor``: the wheeled-robot benchmark of Table IV.

Options shared with the warehouse suite (``dfm2.eval.warehouse.cli``); corridor
defaults: 40 trials, methods ``dwa,dwa+dfm2``, 160×120 camera, library carried.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from dfm2.eval.corridor.bench import (
    CORRIDOR_METHODS,
    METRIC_KEYS,
    CorridorBenchConfig,
    run_corridor_bench,
    summarise_corridor,
    write_corridor_run,
)


def run_corridor_cli(args: argparse.Namespace) -> int:
    """Run the corridor suite from parsed ``dfm2 bench`` arguments."""
    from dfm2.agent.ground.agent import GROUND_METHODS
    from dfm2.eval.warehouse.cli import parse_resolution

    text = args.methods if args.methods is not None else ",".join(CORRIDOR_METHODS)
    methods = tuple(m.strip() for m in text.split(",") if m.strip())
    unknown = [m for m in methods if m not in GROUND_METHODS]
    if unknown:
        raise ValueError(
            f"--methods: unknown {unknown}; corridor methods: {sorted(GROUND_METHODS)}"
        )
    config = CorridorBenchConfig(
        trials=40 if args.trials is None else args.trials,
        methods=methods,
        first_seed=args.first_seed,
        workers=args.workers,
        resolution=parse_resolution(args.resolution or "160x120"),
        scenario_file=args.scenario,
        library_mode=args.library_mode or "carry",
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
        results = run_corridor_bench(config, progress=lambda r: progress.advance(task))
    summary = summarise_corridor(results, config, time.perf_counter() - t0)
    out = args.out or Path("runs") / time.strftime("bench-corridor-%Y%m%d-%H%M%S")
    write_corridor_run(out, results, summary)
    if args.json:
        keep = ("suite", "trials", "wall_time_s", "methods", "paired")
        doc = {k: summary[k] for k in keep}
        doc["methods"] = {
            m: {k: s[k] for k in (*METRIC_KEYS, "success_pct")}
            for m, s in summary["methods"].items()
        }
        print(json.dumps(doc, indent=2))
        return 0
    Console().print(rich_table(summary))
    errors = sum(s["errors"] for s in summary["methods"].values())
    console.print(
        f"run folder: {out}  (wall {summary['wall_time_s']:.0f} s, library {config.library_mode}"
        + (f", {errors} trial errors — see trials.json)" if errors else ")")
    )
    return 0


def rich_table(summary: dict) -> Table:
    """Table IV in the terminal: mean ± std on successful trials, best in bold."""
    ms = summary["methods"]
    table = Table(
        title=f"Corridor benchmark (Table IV): {summary['trials']} trials, "
        "successful trials: mean ± std"
    )
    for col in (
        "Method",
        "Inlier ratio ↑",
        "Cov. trace ↓",
        "Degradation time (s) ↓",
        "Success (%)",
    ):
        table.add_column(col, justify="left" if col == "Method" else "right")
    best = {}
    for k in METRIC_KEYS:
        vals = {m: s[k]["mean"] for m, s in ms.items() if np.isfinite(s[k]["mean"])}
        if vals:
            best[k] = (max if k == "inlier_ratio" else min)(vals, key=vals.get)
    fmts = {"inlier_ratio": "{:.3f} ± {:.3f}", "cov_trace": "{:.4f} ± {:.4f}"}
    for m, s in ms.items():
        cells = []
        for k in METRIC_KEYS:
            text = fmts.get(k, "{:.2f} ± {:.2f}").format(s[k]["mean"], s[k]["std"])
            cells.append(f"[bold]{text}[/bold]" if best.get(k) == m and len(ms) > 1 else text)
        table.add_row(m, *cells, f"{s['success_pct']:.1f}")
    return table
