"""The skeleton every benchmark suite shares: its settings checks, trial scenarios at
the configured camera resolution, failed-trial records, running the work units
(serially or in spawned workers) and writing a run folder.

A suite supplies its own config (a frozen dataclass with ``trials``, ``methods``,
``first_seed``, ``workers``, ``library_mode``), its trial result dataclass (``method``,
``trial``, ``seed``, ``outcome``, ``wall_time_s``, ``error`` and metric fields) and a
job function ``job(*args, report=callback) -> list[result]`` that flies one work unit.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import typing
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

from dfm2._checks import check_count
from dfm2._files import write_text_atomic
from dfm2._parse import loads_json
from dfm2.eval.common.workers import collect, spawn_pool
from dfm2.sim.core.specs import CAMERA_BACKENDS
from dfm2.sim.core.splits import check_seed_range, check_split, first_seed

R = TypeVar("R")
LIBRARY_MODES = ("fresh", "carry")
MAX_TRIALS = 10_000  # trials per method of one run (the paper's tables use 25-40)
# worker processes per core of this machine (each holds a simulator, ~0.3-0.5 GB;
# more workers than cores only queue): --workers is at most this × the cores
MAX_WORKERS_PER_CORE = 4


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
    if config.library_mode not in LIBRARY_MODES:
        raise ValueError(f"library_mode: 'fresh' or 'carry', got {config.library_mode!r}")
    if not config.methods:
        raise ValueError("methods: need at least one method")
    backend = getattr(config, "camera_backend", None)
    if backend is not None and backend not in CAMERA_BACKENDS:
        raise ValueError(
            f"camera_backend: one of {', '.join(CAMERA_BACKENDS)} or None, got {backend!r}"
        )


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


class JobRunner:
    """Runs a suite's work units in this process (``workers <= 1``) or in a spawned
    pool of ``pool_size`` processes (default ``workers``) that exit with this one; use
    as a context manager. Results do not depend on which: each work unit is
    deterministic and runs whole in one process."""

    def __init__(self, workers: int, pool_size: int | None = None) -> None:
        self.workers = int(workers)
        self.pool_size = max(1, pool_size if pool_size is not None else self.workers)
        self._stack = contextlib.ExitStack()
        self._pool: Any = None
        self._queue: Any = None

    def __enter__(self) -> JobRunner:
        if self.workers > 1:
            self._pool, self._queue = self._stack.enter_context(spawn_pool(self.pool_size))
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    def map(self, fn: Callable[..., R], *iterables: Sequence[Any]) -> list[R]:
        """``[fn(*args) for args in zip(*iterables)]``, in the pool when there is one."""
        if self._pool is None:
            return [fn(*args) for args in zip(*iterables, strict=True)]
        return list(self._pool.map(fn, *iterables))

    def run(
        self,
        job: Callable[..., list[R]],
        jobs: Sequence[tuple[Any, ...]],
        progress: Callable[[R], None] | None = None,
    ) -> list[R]:
        """Every work unit's results, ``job(*args, report=...)`` for each ``args`` in
        ``jobs``; ``progress`` gets each trial's result as it finishes."""
        if self._pool is None:
            results: list[R] = []
            for args in jobs:
                results += job(*args, report=progress)
            return results
        futures = [self._pool.submit(_queued_job, job, args, self._queue) for args in jobs]
        return collect(futures, self._queue, progress)


def _queued_job(job: Callable[..., list[R]], args: tuple[Any, ...], queue: Any) -> list[R]:
    def report(result: R) -> None:
        with contextlib.suppress(OSError, EOFError):  # progress channel gone: keep working
            queue.put(result)

    return job(*args, report=report)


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
