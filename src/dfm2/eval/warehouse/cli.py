"""``dfm2 bench`` (the default suite): the warehouse benchmark of Table III from the
command line; the options are :mod:`dfm2.eval.bench_cli`'s."""

from __future__ import annotations

import argparse
import json

from rich.console import Console
from rich.table import Table

from dfm2._text import literal
from dfm2.eval.common.cli import SuiteCommand, SuiteDefaults, print_footer, suite_settings
from dfm2.eval.warehouse import bench
from dfm2.eval.warehouse.outcomes import OUTCOME_COLUMNS, outcome_cells

WAREHOUSE_SUITE = SuiteCommand(
    kind="bench warehouse",
    folder="bench",
    defaults=SuiteDefaults(trials=25, methods=bench.DEFAULT_METHODS, resolution="240x180"),
    config_type=bench.BenchConfig,
    run=bench.run_bench,
    summarise=bench.summarise,
    write=bench.write_run,
    run_config=bench.run_config,
)


def run_warehouse_cli(args: argparse.Namespace) -> int:
    """Run the warehouse suite from parsed ``dfm2 bench`` arguments."""
    from dfm2.agent.methods import METHODS

    suite = WAREHOUSE_SUITE
    saved = suite.saved_run(args)
    settings = suite_settings(args, suite.defaults, METHODS, saved)
    if args.cruise_speed is not None or saved is None:
        settings["cruise_speed_mps"] = args.cruise_speed
    settings["record_dir"] = None if args.record is None else str(args.record)
    settings["rerun_dir"] = None if args.rerun is None else str(args.rerun)
    config = suite.config(settings, saved)
    console = Console(stderr=True)
    summary, out = suite.execute(config, args, console)
    if args.json:
        print(json.dumps({k: v for k, v in summary.items() if k != "config"}, indent=2))
        return 0
    table = Table(
        title=literal(
            f"Warehouse benchmark: {config.trials} trials ({config.split} split), perception "
            f"{config.perception or 'realistic (default)'} (successful trials: mean ± std)"
        )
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
            literal(m),
            bench.mean_std(s, "arrival_time_s"),
            bench.mean_std(s, "path_length_m"),
            f"{s['survival_pct']:.1f}",
            bench.mean_std(s, "cum_disturbance_m"),
            bench.mean_std(s, "norm_cum_disturbance_cm"),
        )
    Console().print(table)
    Console().print(outcome_rich_table(summary))
    print_footer(console, out, summary)
    return 0


def outcome_rich_table(summary: dict) -> Table:
    """How each method's trials ended (:mod:`dfm2.eval.warehouse.outcomes`)."""
    table = Table(title="How the trials ended (crashes by where they happened)")
    for col in ("Method", *OUTCOME_COLUMNS):
        table.add_column(col, justify="left" if col == "Method" else "right")
    for m, s in summary["methods"].items():
        table.add_row(literal(m), *outcome_cells(s))
    return table
