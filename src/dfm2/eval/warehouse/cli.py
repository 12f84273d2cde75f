"""``dfm2 bench`` (the default suite): the warehouse benchmark of Table III from the
command line; the options are :mod:`dfm2.eval.bench_cli`'s."""

from __future__ import annotations

import argparse
import json

from rich.console import Console
from rich.table import Table

from dfm2._text import literal
from dfm2.eval.common.cli import (
    SuiteDefaults,
    print_footer,
    run_folder,
    run_suite,
    suite_settings,
)
from dfm2.eval.common.run_config import RunConfig
from dfm2.eval.warehouse.bench import (
    DEFAULT_METHODS,
    BenchConfig,
    config_from_file,
    mean_std,
    run_bench,
    run_config,
    summarise,
    write_run,
)
from dfm2.eval.warehouse.outcomes import OUTCOME_COLUMNS, outcome_cells

WAREHOUSE_DEFAULTS = SuiteDefaults(trials=25, methods=DEFAULT_METHODS, resolution="240x180")


def run_warehouse_cli(args: argparse.Namespace) -> int:
    """Run the warehouse suite from parsed ``dfm2 bench`` arguments."""
    from dfm2.agent.methods import METHODS

    saved = RunConfig.read(args.config, "bench warehouse") if args.config else None
    settings = suite_settings(args, WAREHOUSE_DEFAULTS, METHODS, saved)
    if args.cruise_speed is not None or saved is None:
        settings["cruise_speed_mps"] = args.cruise_speed
    settings["record_dir"] = None if args.record is None else str(args.record)
    config = config_from_file(saved, **settings) if saved else BenchConfig(**settings)
    console = Console(stderr=True)
    out = run_folder(args.out, "bench")
    summary = run_suite(
        config,
        run_bench,
        summarise,
        write_run,
        run_config,
        out=out,
        console=console,
        quiet=args.json,
    )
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
            mean_std(s, "arrival_time_s"),
            mean_std(s, "path_length_m"),
            f"{s['survival_pct']:.1f}",
            mean_std(s, "cum_disturbance_m"),
            mean_std(s, "norm_cum_disturbance_cm"),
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
