"""``dfm2 bench --suite corridor``: the wheeled-robot benchmark of Table IV.

Options: :mod:`dfm2.eval.bench_cli`; corridor
defaults: 40 trials, methods ``dwa,dwa+dfm2``, 160×120 camera, library carried.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from rich.console import Console
from rich.table import Table

from dfm2._text import literal
from dfm2.eval.common.cli import SuiteCommand, SuiteDefaults, print_footer, suite_settings
from dfm2.eval.corridor import bench
from dfm2.eval.corridor.config import CORRIDOR_METHODS, METRIC_KEYS, CorridorBenchConfig

CORRIDOR_SUITE = SuiteCommand(
    kind="bench corridor",
    folder="bench-corridor",
    defaults=SuiteDefaults(trials=40, methods=CORRIDOR_METHODS, resolution="160x120"),
    config_type=CorridorBenchConfig,
    run=bench.run_corridor_bench,
    summarise=bench.summarise_corridor,
    write=bench.write_corridor_run,
    run_config=bench.run_config,
)


def run_corridor_cli(args: argparse.Namespace) -> int:
    """Run the corridor suite from parsed ``dfm2 bench`` arguments."""
    from dfm2.agent.ground.agent import GROUND_METHODS

    if args.cruise_speed is not None:
        raise ValueError("--cruise-speed: only the warehouse suite takes it")
    for flag in ("record", "rerun"):
        if getattr(args, flag) is not None:
            raise ValueError(f"--{flag}: only the warehouse suite records its trials (yet)")
    suite = CORRIDOR_SUITE
    saved = suite.saved_run(args)
    settings = suite_settings(args, suite.defaults, GROUND_METHODS, saved)
    config = suite.config(settings, saved)
    console = Console(stderr=True)
    summary, out = suite.execute(config, args, console)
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
    print_footer(console, out, summary, note=f", library {config.library_mode}")
    return 0


def rich_table(summary: dict) -> Table:
    """Table IV in the terminal: mean ± std on successful trials, best in bold."""
    ms = summary["methods"]
    table = Table(
        title=literal(
            f"Corridor benchmark (Table IV): {summary['trials']} trials, perception "
            f"{summary['config'].get('perception') or 'realistic (default)'}, "
            "successful trials: mean ± std"
        )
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
        table.add_row(literal(m), *cells, f"{s['success_pct']:.1f}")
    return table
