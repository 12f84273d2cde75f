"""`dfm2 attribution`: Table II — post-hoc (DFM2) vs anticipative cause attribution.

Builds the simulated dataset into ``--dataset`` unless it is already there (then it
is reused; ``--build`` rebuilds it), runs both mechanisms and prints Table II's
columns; results and the resolved configuration go to ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from dfm2._checks import check_count
from dfm2._files import check_output_dir, write_text_atomic
from dfm2._text import literal, shown
from dfm2.eval.attribution.dataset import (
    AttributionDatasetConfig,
    Dataset,
    build_dataset,
    load_dataset,
)
from dfm2.eval.attribution.evaluate import (
    SCORINGS,
    AttributionEvalConfig,
    AttributionResult,
    evaluate_attribution,
)
from dfm2.reasoning.vlm_registry import (
    HAZARD_LISTERS,
    REASONERS,
    make_hazard_lister,
    make_reasoner,
)
from dfm2.sim.core.splits import SPLITS
from dfm2.sim.perception import PRESETS

DEFAULT_DATASET = Path("dfm2-out/attribution-dataset")  # + /<split>-<perception preset>
DEFAULT_OUT = Path("dfm2-out/attribution")  # + /<split>-<perception preset>
_BUILD_LEFTOVERS = {"events", "flights", "index.json", "index.tmp"}
MAX_EVENTS = 10_000  # --events at most (the paper's table has 40; a build flies ~1 per event)
MAX_FLIGHTS = 10_000  # --max-flights at most


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``dfm2 attribution`` to the CLI."""
    p = subparsers.add_parser(
        "attribution",
        help="cause attribution: post-hoc (DFM2) vs anticipative querying (Table II)",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument(
        "--dataset",
        type=Path,
        default=None,
        help=f"dataset directory (default {DEFAULT_DATASET}/<split>-<perception>)",
    )
    p.add_argument(
        "--split",
        choices=(*SPLITS, "both"),
        default="test",
        help="worlds the events come from: test (default; reported results), tune "
        "(development; docs/bench.md, Protocol) or both, side by side (--dataset and "
        "--out are then parents of tune/ and test/)",
    )
    p.add_argument("--build", action="store_true", help="rebuild the dataset even if present")
    p.add_argument(
        "--reasoner", default="offline", help=f"cause reasoner ({', '.join(sorted(REASONERS))})"
    )
    p.add_argument(
        "--lister",
        default=None,
        help="anticipative hazard lister (default: the reasoner's name if a lister of that "
        f"name exists, else offline; {', '.join(sorted(HAZARD_LISTERS))})",
    )
    p.add_argument("--model", default=None, help="model id for a VLM reasoner and lister")
    p.add_argument(
        "--events", type=int, default=40, help="attributable events to collect when building"
    )
    p.add_argument("--max-flights", type=int, default=None, help="flight budget when building")
    p.add_argument(
        "--perception",
        choices=sorted(PRESETS),
        default=None,
        help="simulated perception preset the candidates and views come from (default: "
        "an existing --dataset's, else realistic; oracle: every object in view found "
        "and named truly)",
    )
    p.add_argument(
        "--scoring",
        choices=SCORINGS,
        default="location",
        help="an output is right when it localises on the true object (location, the "
        "default) or when it names the true label (name); both are reported",
    )
    p.add_argument("--json", action="store_true", help="print only the JSON summary")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"output directory (default {DEFAULT_OUT}/<split>-<perception>)",
    )
    p.set_defaults(func=run_cli)


def load_or_build(
    directory: Path,
    config: AttributionDatasetConfig,
    rebuild: bool,
    console: Console,
    perception: str | None = None,
) -> Dataset:
    """The dataset in ``directory``: loaded if it has an index.json (unless
    ``rebuild``; refused if built with another ``perception`` preset than one asked
    for, or from another split than ``config``'s), else built there — only into an
    empty directory or one holding a dataset (or an interrupted build), never over
    other files."""
    if directory.exists() and not directory.is_dir():
        raise ValueError(f"--dataset: {directory} is not a directory")
    if (directory / "index.json").exists() and not rebuild:
        dataset = load_dataset(directory)
        built_with = dataset.index.config.get("perception")
        if perception is not None and built_with != perception:
            raise ValueError(
                f"--dataset: {directory} was built with perception {built_with!r}, not "
                f"{perception!r}; pass --build to rebuild it or another --dataset"
            )
        split = dataset.index.config.get("split", "tune")  # older datasets: seeds 1-130
        if split != config.split:
            raise ValueError(
                f"--dataset: {directory} holds the {split} split, not {config.split}; pass "
                "--build to rebuild it, another --dataset or --split"
            )
        return dataset
    if directory.exists():
        foreign = sorted(p.name for p in directory.iterdir() if not _build_leftover(p.name))
        if foreign:
            raise ValueError(
                f"--dataset: {directory} is not an attribution dataset (no index.json, or "
                f"other files: {', '.join(foreign[:3])}); refusing to build into it"
            )
        (directory / "index.json").unlink(missing_ok=True)  # no stale index if interrupted
        for name in ("events", "flights"):
            shutil.rmtree(directory / name, ignore_errors=True)
    console.print(f"building the attribution dataset in {shown(directory)} (a few minutes) ...")
    build_dataset(directory, config, progress=lambda msg: console.print(f"  {shown(msg)}"))
    return load_dataset(directory)


def _build_leftover(name: str) -> bool:
    """Whether a file name in a dataset folder is one an interrupted build leaves (the
    index's temporary files ``.index.json.*.tmp`` included)."""
    return name in _BUILD_LEFTOVERS or (name.startswith(".index.json.") and name.endswith(".tmp"))


def _backend(kind: str, name: str, model: str | None) -> Any:
    """A reasoner / lister by registered name, checked (API key) before any work."""
    make = make_reasoner if kind == "reasoner" else make_hazard_lister
    registry = REASONERS if kind == "reasoner" else HAZARD_LISTERS
    if name not in registry:
        raise ValueError(f"--{kind}: unknown {name!r}; known: {', '.join(sorted(registry))}")
    try:
        backend = make(name, model=model) if model else make(name)
    except TypeError as exc:
        raise ValueError(f"--model: {kind} {name!r} takes no model ({exc})") from None
    except ImportError as exc:
        raise ValueError(f"--{kind}: {exc}") from None
    check = getattr(backend, "check", None)
    if callable(check):
        try:
            check()
        except Exception as exc:  # missing API key and the like: one clear line
            raise ValueError(f"--{kind} {name}: {exc}") from None
    return backend


def _model_name(backend: Any) -> str:
    model = getattr(getattr(backend, "config", None), "model", None)
    return str(model) if model else str(getattr(backend, "name", type(backend).__name__))


def _config_doc(backend: Any) -> Any:
    cfg = getattr(backend, "config", None)
    return dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg) else None


def run_cli(args: argparse.Namespace) -> int:
    """Entry point of ``dfm2 attribution``."""
    err = Console(stderr=True)
    check_count(args.events, "--events", high=MAX_EVENTS, limit="MAX_EVENTS")
    if args.max_flights is not None:
        check_count(args.max_flights, "--max-flights", high=MAX_FLIGHTS, limit="MAX_FLIGHTS")
    lister_name = args.lister or (args.reasoner if args.reasoner in HAZARD_LISTERS else "offline")
    reasoner = _backend("reasoner", args.reasoner, args.model)
    lister = _backend("lister", lister_name, args.model if lister_name != "offline" else None)
    preset = args.perception or "realistic"
    splits = SPLITS if args.split == "both" else (args.split,)
    # one split: --dataset / --out are its folders; both: parents of <split>/
    folders = {
        split: (
            (
                args.dataset or DEFAULT_DATASET / f"{split}-{preset}",
                args.out or DEFAULT_OUT / f"{split}-{preset}",
            )
            if len(splits) == 1
            else (
                args.dataset / split if args.dataset else DEFAULT_DATASET / f"{split}-{preset}",
                args.out / split if args.out else DEFAULT_OUT / f"{split}-{preset}",
            )
        )
        for split in splits
    }
    for dataset_dir, out in folders.values():  # before any flight
        check_output_dir(dataset_dir, "--dataset")
        check_output_dir(out, "--out")
    summaries = {}
    for split, (dataset_dir, out) in folders.items():
        result, dataset, summary = _run_split(
            args, split, preset, dataset_dir, out, reasoner, lister, lister_name, err
        )
        summaries[split] = summary
        if not args.json:
            _print_table(result, summary["models"], dataset, Console())
            Console().print(literal(f"results: {out / 'results.json'}"))
    if args.json:
        print(json.dumps(summaries[splits[0]] if len(splits) == 1 else summaries, indent=2))
    elif len(splits) > 1:
        Console().print(_splits_table(summaries))
    return 0


def _run_split(
    args: argparse.Namespace,
    split: str,
    preset: str,
    dataset_dir: Path,
    out: Path,
    reasoner: Any,
    lister: Any,
    lister_name: str,
    err: Console,
) -> tuple[AttributionResult, Dataset, dict[str, Any]]:
    """Build or load one split's dataset, score both mechanisms, write results.json and
    config.json into ``out``; returns (result, dataset, JSON summary)."""
    ds_cfg = AttributionDatasetConfig(n_events_min=args.events, perception=preset, split=split)
    if args.max_flights is not None:
        ds_cfg = dataclasses.replace(ds_cfg, max_flights=args.max_flights)
    dataset = load_or_build(dataset_dir, ds_cfg, args.build, err, args.perception)
    n = len(dataset.attributable_events)
    if n < args.events:
        err.print(
            f"note: {shown(dataset_dir)} holds {n} attributable events (< --events {args.events}); "
            "scoring those (--build to rebuild)",
            soft_wrap=True,
        )
    eval_cfg = AttributionEvalConfig(scoring=args.scoring)
    result = evaluate_attribution(dataset, reasoner, lister, eval_cfg)
    models = {"post_hoc": _model_name(reasoner), "anticipative": _model_name(lister)}
    summary = {**result.to_json(), "models": models, "dataset": str(dataset_dir), "split": split}
    out.mkdir(parents=True, exist_ok=True)
    details = {**result.to_json(details=True), "models": models, "counts": dataset.index.counts}
    write_text_atomic(out / "results.json", json.dumps(details, indent=2))
    command = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    command.pop("func", None)
    resolved = {
        "command": command,
        "lister": lister_name,
        "dataset_config": dataset.index.config,
        "eval_config": dataclasses.asdict(eval_cfg),
        "reasoner_config": _config_doc(reasoner),
        "lister_config": _config_doc(lister),
    }
    write_text_atomic(out / "config.json", json.dumps(resolved, indent=2))
    return result, dataset, summary


def _splits_table(summaries: dict[str, dict[str, Any]]) -> Table:
    """Post-hoc and anticipative MRR per scene, the splits side by side."""
    table = Table(title="Attribution MRR per scene: tune and test splits side by side")
    table.add_column("Scene")
    for split in summaries:
        for col in ("events", "post-hoc MRR", "anticipative MRR"):
            table.add_column(f"{split} {col}", justify="right")
    scenes = sorted({sc for s in summaries.values() for sc in s["by_scene"]})
    for scene in [*scenes, "all"]:
        cells = []
        for s in summaries.values():
            block = s if scene == "all" else s["by_scene"].get(scene)
            if block is None:
                cells += ["–", "–", "–"]
                continue
            post, anti = block["post_hoc"], block["anticipative"]
            cells += [str(post["n_events"]), f"{post['mrr']:.3f}", f"{anti['mrr']:.3f}"]
        table.add_row(literal(scene), *cells)
    return table


def _print_table(
    result: AttributionResult, models: dict[str, str], dataset: Dataset, console: Console
) -> None:
    scenes = ", ".join(f"{k} {v}" for k, v in sorted(result.by_scene_counts().items()))
    table = Table(
        title=literal(
            f"Causal attribution on {result.post_hoc.n_events} events ({scenes}), "
            f"{dataset.index.config.get('split', 'tune')} split, perception "
            f"{dataset.index.config.get('perception', '?')}, scored by {result.scoring}"
        )
    )
    for col in ("Mechanism", "Model", "Prec@1 (%)", "Output prec. (%)", "MRR", "O_p"):
        table.add_column(col, justify="left" if col in ("Mechanism", "Model") else "right")
    period = dataset.index.config.get("anticipative_period_s", 4.0)
    for label, key in (
        ("Post-hoc (DFM2)", "post_hoc"),
        (f"Anticipative ({period:g} s)", "anticipative"),
    ):
        m = getattr(result, key)
        table.add_row(
            label,
            literal(models[key]),
            f"{100 * m.precision_at_1:.1f}",
            f"{100 * m.output_precision:.1f}",
            f"{m.mrr:.2f}",
            f"{m.outputs_per_query:.1f}",
        )
    console.print(table)
    a = result.anticipative
    console.print(
        "offline = the labels + geometry stand-in for a VLM (dfm2.reasoning.offline). "
        f"O_p = outputs per query (post-hoc: per event; anticipative: per {period:g}-s call); "
        f"anticipative library per event: {a.outputs_per_event:.1f} hazards over "
        f"{a.n_queries} calls. Failures: {shown(result.failures)}."
    )
    if result.by_other is not None:
        other = next(s for s in SCORINGS if s != result.scoring)
        p, q = result.by_other["post_hoc"], result.by_other["anticipative"]
        console.print(
            f"scored by {other}: post-hoc MRR {p.mrr:.2f} (Prec@1 {100 * p.precision_at_1:.1f} %), "
            f"anticipative MRR {q.mrr:.2f} (Prec@1 {100 * q.precision_at_1:.1f} %)."
        )
