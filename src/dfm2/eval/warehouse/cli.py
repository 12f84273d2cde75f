"""``dfm2 bench`` (the default suite): the warehouse benchmark of Table III from the
command line; the options are :mod:`dfm2.eval.bench_cli`'s."""

from __future__ import annotations

import argparse
import json
import time

from rich.console import Console
from rich.table import Table

from dfm2.eval.common.cli import (
    parse_resolution,
    print_footer,
    run_folder,
    run_with_progress,
    split_methods,
)
from dfm2.eval.warehouse.bench import (
    DEFAULT_METHODS,
    BenchConfig,
    mean_std,
    run_bench,
    summarise,
    write_run,
)


def run_warehouse_cli(args: argparse.Namespace) -> int:
    """Run the warehouse suite from parsed ``dfm2 bench`` arguments."""
    from dfm2.agent.methods import METHODS

    defaults = {"trials": 25, "methods": ",".join(DEFAULT_METHODS), "resolution": "240x180"}
    for key, value in {**defaults, "library_mode": "carry"}.items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    methods = split_methods(args.methods)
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
    results = run_with_progress(
        config.trials * len(methods),
        lambda advance: run_bench(config, progress=advance),
        console,
        quiet=args.json,
    )
    summary = summarise(results, config, time.perf_counter() - t0)
    out = run_folder(args.out, "bench")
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
    print_footer(console, out, summary)
    return 0
