"""The skeleton every benchmark suite shares: its settings checks, trial scenarios at
the configured camera resolution, failed-trial records (a broken trial, a lost
worker's) and writing a run folder; the work units run on an executor
(:mod:`dfm2.eval.common.executors`).

A suite supplies its own config (a frozen dataclass with ``trials``, ``methods``,
``first_seed``, ``workers``, ``library_mode``, and optionally ``executor`` and
``address``), its trial result dataclass (``method``,
``trial``, ``seed``, ``outcome``, ``wall_time_s``, ``error`` and metric fields) and a
job function ``job(*args, report=callback) -> list[result]`` that flies one work unit.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from dfm2._checks import check_count, check_number_fields
from dfm2._files import write_text_atomic
from dfm2._parse import loads_json
from dfm2.agent.config_tree import config_from_dict
from dfm2.eval.common.executors import check_executor
from dfm2.eval.common.perception import check_perception
from dfm2.sim.core.specs import CAMERA_BACKENDS
from dfm2.sim.core.splits import check_seed_range, check_split, first_seed

R = TypeVar("R")
LIBRARY_MODES = ("fresh", "carry")
MAX_TRIALS = 10_000  # trials per method of one run (the paper's tables use 25-40)
# worker processes per core of this machine (each holds a simulator, ~0.3-0.5 GB;
# more workers than cores only queue): --workers is at most this × the cores
MAX_WORKERS_PER_CORE = 4


@dataclass(frozen=True)
class SuiteSettings:
    """The settings every benchmark suite's config has; a suite subclasses it with its
    own defaults (trials, methods, resolution), its own fields and its world
    generator's config class (:meth:`world_type`).

    trials: worlds (trial k's seed is ``first_seed + k``); methods: registered agent
    names; first_seed: seed of trial 0 (None: the split's first, 1 or 100 001; every
    trial's seed must lie in the split); workers: processes or Ray tasks at once;
    resolution: camera (width, height) [px]; camera_backend: draw every trial's frames
    with this ``CameraSpec.backend`` (None: the scenarios' own, ``raycast`` by
    default); scenario_file: this scenario file in every trial instead of generated
    worlds (its seed varied per trial); calibration_s: length of the calibration run
    [s]; library_mode: ``"carry"`` (a learning method's library carries over its
    trials, in order, within one work unit) or ``"fresh"`` (empty every trial);
    perception: every agent's simulated perception preset (``oracle``,
    ``realistic``, ``harsh``; None: each agent's own, ``realistic`` by default);
    agents: saved agent configs by method (their ``to_dict()``, from a run's
    config.json), used instead of the registry's; split: ``"test"`` (reported
    results) or ``"tune"`` (development; docs/bench.md "Protocol"); executor: what
    runs the trials, ``"process"`` (this machine's worker processes) or ``"ray"``
    (Ray tasks; :mod:`dfm2.eval.common.executors`); address: the Ray cluster to run on
    (None: a local runtime); world: overrides of the world generator's config fields
    (:func:`world_config`; not with a scenario file).
    """

    trials: int = 25
    methods: tuple[str, ...] = ()
    first_seed: int | None = None
    workers: int = max(1, os.cpu_count() or 1)
    resolution: tuple[int, int] = (240, 180)
    camera_backend: str | None = None
    scenario_file: str | None = None
    calibration_s: float = 10.0
    library_mode: str = "carry"
    perception: str | None = None
    agents: dict[str, Any] = field(default_factory=dict)
    split: str = "test"
    executor: str = "process"
    address: str | None = None
    world: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_suite_config(self)
        check_perception(self.perception)
        world_config(self.world_type(), self)
        check_number_fields(self, ("calibration_s",), strict=True)

    @staticmethod
    def world_type() -> type:
        """The suite's world generator config class (``world``'s fields)."""
        raise NotImplementedError


def check_suite_config(config: Any) -> None:
    """Refuse a suite config whose shared settings are unusable, naming the field; a
    ``first_seed`` of None becomes its split's first seed (1 for tune, 100 001 for
    test), a given one must keep every trial's seed in the split (unless the trials
    fly a scenario file); ``trials`` and ``workers`` are bounded by :data:`MAX_TRIALS`
    and :data:`MAX_WORKERS_PER_CORE` × this machine's cores (``workers`` 1: no pool)."""
    trials = check_count(config.trials, "trials", high=MAX_TRIALS, limit="MAX_TRIALS")
    most = MAX_WORKERS_PER_CORE * (os.cpu_count() or 1)
    check_count(config.workers, "workers", high=most, limit="MAX_WORKERS_PER_CORE × cores")
    check_split(config.split)
    if config.first_seed is None:
        object.__setattr__(config, "first_seed", first_seed(config.split))
    seed = config.first_seed
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 1:
        raise ValueError(
            f"first_seed: must be an integer >= 1 (PyFlyt treats 0 as none), got {seed!r}"
        )
    if getattr(config, "scenario_file", None) is None:
        check_seed_range(config.split, seed, trials)
    check_executor(config)
    if config.library_mode not in LIBRARY_MODES:
        raise ValueError(f"library_mode: 'fresh' or 'carry', got {config.library_mode!r}")
    if not config.methods:
        raise ValueError("methods: need at least one method")
    backend = getattr(config, "camera_backend", None)
    if backend is not None and backend not in CAMERA_BACKENDS:
        raise ValueError(
            f"camera_backend: one of {', '.join(CAMERA_BACKENDS)} or None, got {backend!r}"
        )


def world_config(cls: type[R], config: Any) -> R | None:
    """The world generator's config ``cls`` with a suite config's ``world`` overrides
    (field → value; lists are read as the fields' tuples), None without overrides;
    every problem names ``world.<field>``. A scenario file is flown as it is, so it
    takes no overrides."""
    world = getattr(config, "world", None) or {}
    if not isinstance(world, Mapping):
        raise ValueError(f"world: expected a mapping of generator fields, got {world!r}")
    if not world:
        return None
    if getattr(config, "scenario_file", None) is not None:
        raise ValueError(
            "world: shapes generated worlds only; a scenario file is flown as it is "
            f"(got overrides {sorted(world)} and scenario_file {config.scenario_file!r})"
        )
    defaults = cls()
    nested = [k for k in world if dataclasses.is_dataclass(getattr(defaults, str(k), None))]
    if nested:
        raise ValueError(f"world.{nested[0]}: set by the bench itself (resolution, camera_backend)")
    return config_from_dict(cls, world, "world")


def at_resolution(scenario: R, resolution: tuple[int, int], backend: str | None = None) -> R:
    """``scenario`` with its camera at ``resolution`` (width, height) [px] and, if given,
    drawn by camera ``backend`` (``CameraSpec.backend``)."""
    w, h = resolution
    camera = dataclasses.replace(scenario.camera, width_px=w, height_px=h)  # type: ignore[attr-defined]
    if backend is not None:
        camera = dataclasses.replace(camera, backend=backend)
    return dataclasses.replace(scenario, camera=camera)  # type: ignore[type-var]


def failed_trial(cls: type[R], exc: BaseException, **known: Any) -> R:
    """A trial record of ``cls`` with outcome "error" and the exception's text; its
    other required float fields are NaN, optional ones None."""
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {"outcome": "error", "error": f"{type(exc).__name__}: {exc}"}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if f.name in known or f.name in values or not required:
            continue
        values[f.name] = math.nan if hints[f.name] is float else None
    return cls(**values, **known)


class WorkerLostError(RuntimeError):
    """The process running a trial was lost (it died, or its machine did)."""


def lost_trials(
    cls: type[R],
    units: Sequence[tuple[str, int]],
    done: Sequence[Any],
    first_seed: int,
    reason: str,
) -> list[R]:
    """Error records of ``cls`` for the (method, trial) ``units`` of a work unit whose
    worker was lost for good (``reason``) and that are not among its ``done``
    results: the first one is the trial it was lost in, the others did not run."""
    finished = {(r.method, r.trial) for r in done}  # type: ignore[attr-defined]
    missing = [u for u in units if u not in finished]
    out = []
    for k, (method, trial) in enumerate(missing):
        text = reason if k == 0 else f"not run: the worker of its work unit was lost ({reason})"
        exc = WorkerLostError(text)
        seed = first_seed + trial
        out.append(
            failed_trial(cls, exc, method=method, trial=trial, seed=seed, wall_time_s=math.nan)
        )
    return out


def in_method_order(results: Sequence[R], methods: Sequence[str]) -> list[R]:
    """``results`` sorted by the methods' order, then by trial."""
    order = {m: i for i, m in enumerate(methods)}
    return sorted(results, key=lambda r: (order[r.method], r.trial))  # type: ignore[attr-defined]


def per_method(results: Sequence[R], methods: Sequence[str]) -> list[tuple[str, list[R], list[R]]]:
    """(method, its trials, its successful trials) for each of ``methods`` in order."""
    out = []
    for m in methods:
        rs = [r for r in results if r.method == m]  # type: ignore[attr-defined]
        out.append((m, rs, [r for r in rs if r.success]))  # type: ignore[attr-defined]
    return out


def suite_summary(
    suite: str,
    results: Sequence[R],
    config: Any,
    wall_time_s: float,
    method_stats: Callable[[list[R], list[R]], dict[str, Any]],
    **extra: Any,
) -> dict[str, Any]:
    """A suite's JSON summary: ``{"suite", "trials", "wall_time_s", "methods": {method:
    method_stats(its trials, its successful trials)}, **extra, "config"}`` for the
    methods of ``config`` (a suite's config dataclass) in order."""
    methods = {m: method_stats(rs, ok) for m, rs, ok in per_method(results, config.methods)}
    return {
        "suite": suite,
        "trials": config.trials,
        "wall_time_s": wall_time_s,
        "methods": methods,
        **extra,
        "config": dataclasses.asdict(config),
    }


def outcome_counts(results: Sequence[Any]) -> dict[str, int]:
    """{outcome: trials} in alphabetical order."""
    return {o: sum(r.outcome == o for r in results) for o in sorted({r.outcome for r in results})}


def write_suite_run(
    directory: Path,
    results: Sequence[Any],
    summary: dict[str, Any],
    markdown: Callable[[dict[str, Any]], str],
    figures: Callable[[Path, Sequence[Any], dict[str, Any]], Any] | None = None,
    configs: dict[str, Any] | None = None,
) -> Path:
    """Write summary.json, trials.json, table.md (``markdown(summary)``) and the
    ``figures`` into ``directory``. trials.json is ``{"configs": {method: its resolved
    agent config}, "trials": [one object per trial]}`` (:func:`read_trials`)."""
    directory.mkdir(parents=True, exist_ok=True)
    write_text_atomic(directory / "summary.json", json.dumps(summary, indent=2))
    trials = {"configs": configs or {}, "trials": [dataclasses.asdict(r) for r in results]}
    write_text_atomic(directory / "trials.json", json.dumps(trials, indent=1))
    write_text_atomic(directory / "table.md", markdown(summary))
    if figures is not None:
        figures(directory, results, summary)
    return directory


def read_trials(directory: Path) -> list[dict[str, Any]]:
    """The per-trial objects of a run folder's trials.json (see :func:`write_suite_run`)."""
    path = Path(directory) / "trials.json"
    doc = loads_json(path.read_text())
    if not isinstance(doc, dict) or not isinstance(doc.get("trials"), list):
        raise ValueError(f"{path}: not a dfm2 trials.json (no 'trials' list)")
    return doc["trials"]
