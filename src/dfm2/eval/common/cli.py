"""What every study's command line shares: option parsing, the progress bar over a
run's trials, the run folder and the closing line."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from dfm2._files import check_output_dir
from dfm2._text import printable
from dfm2.eval.common.run_config import RunConfig, suite_config

R = TypeVar("R")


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


def add_run_options(parser: argparse.ArgumentParser, folder: str) -> None:
    """The options every command that writes a run folder takes: ``--config`` (run a
    saved config.json again), ``--out`` (the folder, default ``runs/<folder>-<time>``)
    and ``--json`` (print only the JSON summary)."""
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help="run again with a run folder's config.json (options given here win)",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help=f"run folder (default runs/{folder}-<time>)"
    )
    parser.add_argument("--json", action="store_true", help="print only the JSON summary")


def run_printer(console: Console | None, command: str, header: str) -> Callable[..., None]:
    """Print a run's header line ``dfm2 <command>: <header>`` (``header`` is rich
    markup: escape the user's text in it) and return the printer of the run's further
    lines: ``console.print``, or one that prints nothing when ``console`` is None
    (``--json``: stdout carries only the JSON)."""
    show = console.print if console is not None else (lambda *a, **k: None)
    show(f"[bold]dfm2 {command}[/bold]: {header}")
    return show


def split_methods(text: str) -> tuple[str, ...]:
    """``--methods "a, b,"`` → ("a", "b")."""
    return tuple(m.strip() for m in text.split(",") if m.strip())


@dataclass(frozen=True)
class SuiteDefaults:
    """A suite's defaults for ``dfm2 bench``: trials, methods and camera resolution."""

    trials: int
    methods: tuple[str, ...]
    resolution: str


def suite_settings(
    args: argparse.Namespace,
    defaults: SuiteDefaults,
    known: Collection[str],
    saved: RunConfig | None = None,
) -> dict[str, Any]:
    """The settings every suite config takes, from ``dfm2 bench`` arguments: an option
    given on the command line, else the ``saved`` run's setting (``--config``), else
    this suite's default (``--library-mode``: carry). Unknown ``--methods`` are refused
    with the ``known`` names (a saved run's agents count as known)."""
    old = saved.settings if saved is not None else {}
    known = {*known, *(saved.agents if saved is not None else {})}

    def pick(arg: Any, key: str, default: Any) -> Any:
        return arg if arg is not None else old.get(key, default)

    chosen = split_methods(args.methods) if args.methods is not None else None
    chosen = tuple(chosen if chosen is not None else old.get("methods", defaults.methods))
    unknown = [m for m in chosen if m not in known]
    if unknown:
        raise ValueError(f"--methods: unknown {unknown}; known: {sorted(known)}")
    res = parse_resolution(args.resolution) if args.resolution else None
    split = getattr(args, "split", None)
    return {
        "trials": pick(args.trials, "trials", defaults.trials),
        "methods": chosen,
        "split": pick(split, "split", "test"),
        # a new --split starts at its own first seed unless --first-seed says otherwise
        "first_seed": pick(args.first_seed, "first_seed", None)
        if split is None
        else args.first_seed,
        "workers": args.workers,
        "resolution": tuple(pick(res, "resolution", parse_resolution(defaults.resolution))),
        "scenario_file": pick(args.scenario, "scenario_file", None),
        "library_mode": pick(args.library_mode, "library_mode", "carry"),
        "perception": pick(getattr(args, "perception", None), "perception", None),
        "camera_backend": pick(getattr(args, "camera_backend", None), "camera_backend", None),
        **executor_settings(args, old),
    }


def add_executor_options(parser: argparse.ArgumentParser) -> None:
    """``--executor NAME`` and ``--address ADDR``: what runs the trials
    (:mod:`dfm2.eval.common.executors`)."""
    from dfm2.eval.common.executors import EXECUTORS

    parser.add_argument(
        "--executor",
        default=None,
        help=f"what runs the trials: {', '.join(EXECUTORS)} (default process: worker "
        "processes on this machine; ray: Ray tasks; docs/bench.md)",
    )
    parser.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="with --executor ray: the Ray cluster to run on (auto, HOST:6379; "
        "default: a local Ray runtime)",
    )


def executor_settings(args: argparse.Namespace, saved: dict[str, Any]) -> dict[str, Any]:
    """``executor`` (``--executor``, else the ``saved`` run's, else process) and
    ``address`` (``--address``: like ``--workers``, always this machine's)."""
    executor = getattr(args, "executor", None)
    return {
        "executor": executor if executor is not None else saved.get("executor", "process"),
        "address": getattr(args, "address", None),
    }


@dataclass(frozen=True)
class SuiteCommand:
    """One suite of ``dfm2 bench``: the name its config.json goes by (``kind``, e.g.
    ``"bench warehouse"``), its run folder's prefix, its defaults and config class, and
    the functions that run it (``run(config, progress=...)``), summarise its results
    (``summarise(results, config, wall_time_s)``), write its run folder
    (``write(folder, results, summary, agent_configs)``) and resolve its config.json
    (``run_config(config)``)."""

    kind: str
    folder: str
    defaults: SuiteDefaults
    config_type: type
    run: Callable[..., Sequence[Any]]
    summarise: Callable[[Sequence[Any], Any, float], dict[str, Any]]
    write: Callable[[Path, Sequence[Any], dict[str, Any], dict[str, Any]], Any]
    run_config: Callable[[Any], RunConfig]

    def saved_run(self, args: argparse.Namespace) -> RunConfig | None:
        """The run folder's config.json that ``--config`` names, if any."""
        return RunConfig.read(args.config, self.kind) if args.config else None

    def config(self, settings: dict[str, Any], saved: RunConfig | None) -> Any:
        """The suite config of ``settings``, over the ``saved`` run's when there is one."""
        return (
            suite_config(self.config_type, saved, **settings)
            if saved
            else self.config_type(**settings)
        )

    def execute(
        self, config: Any, args: argparse.Namespace, console: Console
    ) -> tuple[dict[str, Any], Path]:
        """:func:`run_suite` into the run folder ``--out`` names (else a new one):
        the summary and the folder."""
        out = run_folder(args.out, self.folder)
        return run_suite(config, self, out=out, console=console, quiet=args.json), out


def run_suite(
    config: Any, suite: SuiteCommand, *, out: Path, console: Console, quiet: bool
) -> dict[str, Any]:
    """``suite.run(config, progress=...)`` under a progress bar, then its summary (with
    the wall time) written by ``suite.write`` (with every method's resolved agent
    config) into the run folder ``out`` beside the run's config.json
    (``suite.run_config(config)``); returns the summary."""
    t0 = time.perf_counter()
    results = run_with_progress(
        config.trials * len(config.methods),
        lambda advance: suite.run(config, progress=advance),
        console,
        quiet=quiet,
    )
    summary = suite.summarise(results, config, time.perf_counter() - t0)
    resolved = suite.run_config(config)
    suite.write(out, results, summary, resolved.agents)
    resolved.write(out)
    return summary


def run_with_progress(
    total: int, run: Callable[[Callable[[Any], None]], R], console: Console, *, quiet: bool
) -> R:
    """``run(advance)`` under a progress bar of ``total`` trials (none when ``quiet``);
    ``advance`` is called once per finished trial."""
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn())
    with Progress(*columns, TimeElapsedColumn(), console=console, disable=quiet) as progress:
        task = progress.add_task("trials", total=total)
        return run(lambda _result: progress.advance(task))


def run_folder(out: Path | None, prefix: str) -> Path:
    """``out``, or ``runs/<prefix>-<local time>``, checked before the run starts: a
    folder it can write or create (:func:`dfm2._files.check_output_dir`, an
    ``OSError`` naming the path otherwise). Creates nothing."""
    default = Path("runs") / time.strftime(f"{prefix}-%Y%m%d-%H%M%S")
    return check_output_dir(out or default, "--out")


def print_footer(console: Console, out: Path, summary: dict[str, Any], note: str = "") -> None:
    """The run folder, wall time and trial errors of a finished run."""
    errors = sum(s["errors"] for s in summary["methods"].values())
    console.print(
        f"run folder: {printable(out)}  (wall {summary['wall_time_s']:.0f} s{note}"
        + (f", {errors} trial errors — see trials.json)" if errors else ")"),
        markup=False,
        highlight=False,
    )
