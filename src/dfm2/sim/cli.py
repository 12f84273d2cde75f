"""``dfm2 scenario …``: generate and validate scenario files (schema: docs/scenarios.md).

dfm2 scenario generate [--seed N] [-o FILE]   (TOML to stdout without -o; summary to stderr)
dfm2 scenario validate FILE                   (OK + summary, or the error and exit code 2)
dfm2 scenario show FILE [-o PNG] [--height Z] (top-down PNG: racks, clutter, hazards,
                                               jet footprints at height Z, start, goal)
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from rich.console import Console
from rich.text import Text

from dfm2._commands import command_group
from dfm2._text import literal
from dfm2.sim.drone.scenario import HAZARD_KINDS, Scenario
from dfm2.sim.drone.scenario_io import dump_scenario, load_scenario, save_scenario
from dfm2.sim.drone.warehouse import generate


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``scenario`` command group to the ``dfm2`` parser."""
    actions = command_group(
        subparsers,
        "scenario",
        "generate and validate simulation scenario files",
        "Generate seeded warehouse missions and validate scenario files (TOML).",
    )
    gen = actions.add_parser(
        "generate",
        help="write the warehouse mission of a seed as TOML",
        description="Write the warehouse mission of a seed as TOML (stdout unless -o).",
    )
    gen.add_argument("--seed", type=int, default=1, metavar="N", help="seed >= 1 (default 1)")
    gen.add_argument("-o", "--output", type=Path, metavar="FILE", help="write FILE, not stdout")
    gen.set_defaults(func=_cmd_generate)
    val = actions.add_parser(
        "validate", help="check a scenario file", description="Check a scenario file."
    )
    val.add_argument("file", type=Path, metavar="FILE")
    val.set_defaults(func=_cmd_validate)
    show = actions.add_parser(
        "show",
        help="draw a scenario top-down as a PNG",
        description="Draw racks, clutter, hazards with their wind footprint, start and goal.",
    )
    show.add_argument("file", type=Path, metavar="FILE")
    show.add_argument("-o", "--output", type=Path, metavar="PNG", help="default FILE.png")
    show.add_argument("--height", type=float, default=None, help="wind slice z [m] (start z)")
    show.set_defaults(func=_cmd_show)


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}{'' if count == 1 else 's'}"


def scenario_summary(scenario: Scenario) -> str:
    """One line: aisles, racks, clutter objects, hazards by kind, decoys, mission."""
    kinds = Counter(h.kind for h in scenario.hazards)
    by_kind = ", ".join(f"{kinds[k]} {k}" for k in HAZARD_KINDS if kinds[k])
    decoys = sum(c.decoy for c in scenario.clutter)
    w, r = scenario.world, scenario.robot
    start, goal = (", ".join(f"{v:g}" for v in p) for p in (r.start_m, r.goal_m))
    return (
        f"{scenario.name}: {_n(len(w.aisles), 'aisle')}, {_n(len(w.racks), 'rack')}, "
        f"{_n(len(scenario.clutter) - decoys, 'clutter object')}, "
        f"{_n(len(scenario.hazards), 'hazard')} ({by_kind or 'none'}), {_n(decoys, 'decoy')}; "
        f"start ({start}) → goal ({goal})"
    )


def _cmd_generate(args: argparse.Namespace) -> int:
    scenario = generate(args.seed)
    err = Console(stderr=True, soft_wrap=True, highlight=False)
    summary = literal(scenario_summary(scenario))
    if args.output is None:
        sys.stdout.write(dump_scenario(scenario))
        err.print(Text.assemble(("generated ", "bold green"), summary))
        return 0
    path = save_scenario(scenario, args.output)
    err.print(Text.assemble(("wrote ", "bold green"), literal(f"{path}: "), summary))
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.file)
    out = Console(soft_wrap=True, highlight=False)
    text = literal(f"{args.file}: {scenario_summary(scenario)}")
    out.print(Text.assemble(("OK ", "bold green"), text))
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dfm2.sim.drone.layout import plot_layout

    scenario = load_scenario(args.file)
    if args.height is not None and not 0.0 <= args.height <= scenario.world.size_m[2]:
        raise ValueError(
            f"--height: must be within the world's height [0, {scenario.world.size_m[2]:g}] m, "
            f"got {args.height:g}"
        )
    out = args.output or args.file.with_suffix(".png")
    sx, sy, _ = scenario.world.size_m
    fig, ax = plt.subplots(figsize=(min(4 + sx / 4, 24), min(2 + sy / 4, 18)))
    plot_layout(ax, scenario, height_m=args.height)
    ax.set_title(scenario_summary(scenario).split(";")[0], fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    Console(soft_wrap=True, highlight=False).print(
        Text.assemble(("wrote ", "bold green"), literal(out))
    )
    return 0
