"""The tuning grid of docs/bench.md ("Equal effort"): every method's free constants,
one at a time around its default, on tune-split warehouses, in one bench run.

Each cell is a method with one config field set (named ``method[field=value]``,
flown from its resolved config like a saved run's agents). The rule that picks a
value, the same for every method: highest survival; ties to the lower mean
cumulative disturbance D, then to the default. Prints a table of every cell and the
pick per (method, field); writes the bench run folder (trials.json, summary.json)
under ``--out``.

    HF_HUB_OFFLINE=1 .venv/bin/python benchmarks/tune_grid.py --trials 10 --out runs/tune-grid

The same cells as a sweep file: ``sweeps/tune-grid.toml`` (``dfm2 sweep``, either
executor, resumable; a test checks it flies these agents). This script stays one
bench run: its cells share each trial's calibration flight, where a sweep's cells,
each a bench run of its own, fly their own.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from dfm2.agent import method_config
from dfm2.eval.warehouse.bench import BenchConfig, run_bench, summarise, write_run

# (method, dotted config field, values); the method's default is one of the values
GRID: tuple[tuple[str, str, tuple[Any, ...]], ...] = (
    ("pro-active", "hazard.gaussian_sigma_per_clearance", (0.25, 0.5, 1.0)),
    ("pro-active", "hazard.gaussian_weight", (0.5, 1.0, 2.0)),
    ("pro-active-avoid", "hazard.keep_out_min_voxels", (1, 10, 30)),
    ("dfm2-avoid-1.5", "hazard.keep_out_min_voxels", (1, 10, 30)),
    ("dfm2", "hazard.kappa", (0.5, 1.0, 2.0)),
    ("dfm2-anticipative", "hazard.prior_weight", (0.25, 0.5, 1.0)),
)
FIRST_SEED = 201  # tune split; not the world-calibration seeds (101-140) nor 1-25


def _get(config: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        config = getattr(config, part)
    return config


def cells() -> dict[str, tuple[str, str, Any, dict[str, Any]]]:
    """{cell name: (method, field, value, resolved agent config dict)}; a method's
    default config is one cell (``method`` itself), shared by its fields."""
    out: dict[str, tuple[str, str, Any, dict[str, Any]]] = {}
    for method, dotted, values in GRID:
        default = _get(method_config(method), dotted)
        for v in values:
            name = method if v == default else f"{method}[{dotted.split('.')[-1]}={v}]"
            cfg = method_config(method, {dotted: v})
            out.setdefault(name, (method, dotted, v, cfg.to_dict()))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=FIRST_SEED)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", type=Path, default=Path("runs/tune-grid"))
    args = p.parse_args()
    grid = cells()
    methods = ("droan-gl", *grid)
    extra = {} if args.workers is None else {"workers": args.workers}
    config = BenchConfig(
        trials=args.trials,
        methods=methods,
        split="tune",
        first_seed=args.first_seed,
        agents={name: cfg for name, (_m, _f, _v, cfg) in grid.items()},
        **extra,
    )
    t0 = time.perf_counter()
    results = run_bench(config)
    summary = summarise(results, config, time.perf_counter() - t0)
    write_run(args.out, results, summary, config.agents)
    wall = summary["wall_time_s"]
    print(f"{args.trials} tune trials from seed {args.first_seed}, wall {wall:.0f} s")
    print("| cell | survival % | D [m] (mean) | path [m] (mean) | goal/crash/timeout |")
    print("|---|---|---|---|---|")
    for name in methods:
        s = summary["methods"][name]
        o = s["outcomes"]
        print(
            f"| {name} | {s['survival_pct']:.0f} | {s['cum_disturbance_m']['mean']:.3f} | "
            f"{s['path_length_m']['mean']:.1f} | {o['goal']}/{o['crash']}/{o['timeout']} |"
        )
    picks = {}
    for method, dotted, values in GRID:
        default = _get(method_config(method), dotted)
        rows = []
        for v in values:
            name = method if v == default else f"{method}[{dotted.split('.')[-1]}={v}]"
            s = summary["methods"][name]
            d = s["cum_disturbance_m"]["mean"]
            rows.append((-s["survival_pct"], d if d == d else float("inf"), v != default, v))
        picks[f"{method} {dotted}"] = min(rows)[-1]
    print(json.dumps({"picks": picks}, indent=1))


if __name__ == "__main__":
    main()
