"""The ``ray`` executor: a suite's work units as Ray tasks, on a local Ray runtime
(started here, stopped with the executor) or on an existing cluster (``address``:
``"auto"``, ``"HOST:6379"``, ``"ray://HOST:10001"``; docs/bench.md, "On a Ray
cluster"). A runtime this process already runs (``ray.init`` by the caller) is used
as it is.

Each task takes ``cores // workers`` of this machine's cores (at least 1) as its
``num_cpus`` and caps its math-library threads at that many, as the process pool's
workers do (:func:`~dfm2.eval.common.workers.limit_threads`); a local runtime gets
``workers`` tasks' worth of CPUs, so ``workers`` run at once.

Progress: each task puts its finished trials on a Ray queue (an actor) that the
driver drains while it waits on the tasks, so the callback sees every trial as it
finishes, as with the process pool.

A lost worker (the process died, its node went down, it ran out of memory): the
work unit runs again from its start, once; its trials are deterministic, so the
retry repeats the trials the first attempt reported (not reported again) and carries
on from the one it was lost in, whose record notes the loss (``worker_lost``). A
unit lost twice gets the suite's ``lost`` records for its unfinished trials; the
other units are not affected. An exception a job raises is not a lost worker: it
fails the run, as with the process pool.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from dfm2.eval.common.workers import limit_threads

R = TypeVar("R")
log = logging.getLogger(__name__)

LOCAL_OBJECT_STORE_BYTES = 256 * 1024**2
"""Object store of a local runtime: trial records are small, the default (30 % of
the machine's memory) would only take memory from the simulators."""
RETRIES = 1
"""Times a work unit whose worker was lost runs again."""


def _ray() -> Any:
    try:
        import ray
    except ImportError:  # pragma: no cover - ray is installed with dfm2's dependencies
        raise ValueError("executor: 'ray' needs the ray package (pip install ray)") from None
    return ray


def _run_capped(fn: Callable[..., R], threads: int, args: tuple[Any, ...]) -> R:
    """``fn(*args)`` in a Ray worker with its math threads capped at ``threads``."""
    limit_threads(threads)
    return fn(*args)


def _run_reporting(
    job: Callable[..., list[R]],
    args: tuple[Any, ...],
    queue: Any,
    key: tuple[int, int],
    threads: int,
) -> list[R]:
    """One attempt ``key`` = (unit, attempt) of a work unit in a Ray worker: each
    finished trial goes on ``queue`` as (key, its index in the unit, result)."""
    limit_threads(threads)
    count = 0

    def report(result: R) -> None:
        nonlocal count
        try:
            queue.put((key, count, result))
        except Exception:  # progress channel gone: keep working
            log.debug("progress queue unavailable", exc_info=True)
        count += 1

    return job(*args, report=report)


def _with_note(result: R, note: str) -> R:
    """``result`` with its ``worker_lost`` field set to ``note`` (unchanged if it has
    none)."""
    is_record = dataclasses.is_dataclass(result) and not isinstance(result, type)
    if is_record and any(f.name == "worker_lost" for f in dataclasses.fields(result)):
        return dataclasses.replace(result, worker_lost=note)  # type: ignore[type-var]
    return result


class _Unit:
    """One work unit's bookkeeping: which attempt runs, what the attempts reported,
    how many trials progress has seen, and the trials a lost worker died in."""

    def __init__(self, args: tuple[Any, ...]) -> None:
        self.args = args
        self.attempt = 0
        self.current: list[Any] = []  # this attempt's reports, in order
        self.best: list[Any] = []  # the longest run of trials any attempt reported
        self.told = 0  # trials passed to progress, by any attempt
        self.notes: dict[int, str] = {}  # trial index in the unit → loss note

    def report(self, attempt: int, index: int, result: Any) -> Any | None:
        """The report of trial ``index`` by ``attempt``: the result to pass to progress
        (noted if a lost worker died in it), or None when progress has seen that trial
        already (the attempts agree: each trial is deterministic) or the report is a
        lost attempt's late one."""
        if attempt != self.attempt:
            return None
        self.current.append(result)
        if len(self.current) > len(self.best):
            self.best = list(self.current)
        if index < self.told:
            return None
        self.told = index + 1
        return _with_note(result, self.notes[index]) if index in self.notes else result

    def lose(self, reason: str) -> int:
        """The current attempt's worker is lost: note the trial it was in, start the
        next attempt's bookkeeping; returns how many trials the lost one finished."""
        finished = len(self.current)
        self.notes[finished] = (
            f"the worker running this trial was lost ({reason}); its work unit ran again"
        )
        self.attempt += 1
        self.current = []
        return finished

    def noted(self, results: list[Any]) -> list[Any]:
        """``results`` (the unit's trials in order) with the loss notes."""
        for k, note in self.notes.items():
            if k < len(results):
                results[k] = _with_note(results[k], note)
        return results


class RayExecutor:
    """Work units as Ray tasks (module docstring); use as a context manager. Runs
    from several threads at once share the runtime (each has its own queue)."""

    parallel = True

    def __init__(self, workers: int, pool_size: int | None = None, address: str | None = None):
        self.workers = max(1, int(workers))
        self.address = address
        self.threads = max(1, (os.cpu_count() or 1) // self.workers)
        self._owns_runtime = False

    def __enter__(self) -> RayExecutor:
        ray = _ray()
        if not ray.is_initialized():
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.address is None:
                options.update(
                    num_cpus=self.workers * self.threads,
                    object_store_memory=LOCAL_OBJECT_STORE_BYTES,
                )
            try:
                ray.init(address=self.address, **options)
            except ConnectionError as exc:
                raise ValueError(f"address: no Ray cluster at {self.address!r} ({exc})") from None
            self._owns_runtime = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._owns_runtime:
            _ray().shutdown()
            self._owns_runtime = False

    def _remote(self, fn: Callable[..., Any], retries: int) -> Any:
        return _ray().remote(fn).options(num_cpus=self.threads, max_retries=retries)

    def map(self, fn: Callable[..., R], *iterables: Sequence[Any]) -> list[R]:
        """``[fn(*args) for args in zip(*iterables)]`` as Ray tasks (a task whose
        worker is lost runs again once, by Ray)."""
        task = self._remote(_run_capped, RETRIES)
        refs = [task.remote(fn, self.threads, args) for args in zip(*iterables, strict=True)]
        return list(_ray().get(refs))

    def run(
        self,
        job: Callable[..., list[R]],
        jobs: Sequence[tuple[Any, ...]],
        progress: Callable[[R], None] | None = None,
        lost: Callable[[tuple[Any, ...], list[Any], str], list[Any]] | None = None,
    ) -> list[R]:
        """Every work unit's results (:class:`~dfm2.eval.common.executors.Executor`);
        a lost worker as in the module docstring."""
        ray = _ray()
        from ray.util.queue import Queue

        queue = Queue(actor_options={"num_cpus": 0})
        task = self._remote(_run_reporting, 0)  # retries are ours: a loss is noted
        units = [_Unit(args) for args in jobs]
        pending: dict[Any, int] = {}
        results: list[R] = []

        def submit(i: int) -> None:
            key = (i, units[i].attempt)
            pending[task.remote(job, units[i].args, queue, key, self.threads)] = i

        def tell(result: Any) -> None:
            if progress is not None:
                progress(result)

        def drain() -> None:
            n = queue.qsize()
            for (i, attempt), index, result in queue.get_nowait_batch(n) if n else []:
                told = units[i].report(attempt, index, result)
                if told is not None:
                    tell(told)

        try:
            for i in range(len(units)):
                submit(i)
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                drain()
                for ref in ready:
                    i = pending.pop(ref)
                    try:
                        results += units[i].noted(list(ray.get(ref)))
                    except ray.exceptions.RayTaskError:
                        raise  # the job's own exception (as the process pool raises it)
                    except ray.exceptions.RayError as exc:
                        drain()
                        results += self._lost(i, units[i], exc, submit, tell, lost)
        finally:
            queue.shutdown()
        return results

    @staticmethod
    def _lost(
        i: int,
        unit: _Unit,
        exc: BaseException,
        submit: Callable[[int], None],
        tell: Callable[[Any], None],
        lost: Callable[[tuple[Any, ...], list[Any], str], list[Any]] | None,
    ) -> list[Any]:
        """A lost attempt of unit ``i``: run it again (nothing to add yet) or, lost
        :data:`RETRIES` + 1 times, the trials it finished and ``lost``'s records of
        the others."""
        text = str(exc).strip().splitlines()
        reason = f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
        finished = unit.lose(reason)
        if unit.attempt <= RETRIES:
            log.warning(
                "ray: work unit %d lost its worker after %d finished trials (%s); running it again",
                i,
                finished,
                reason,
            )
            submit(i)
            return []
        done = unit.noted(list(unit.best))
        why = f"worker lost {unit.attempt} times ({reason})"
        if lost is None:
            raise RuntimeError(f"ray: work unit {i}: {why}") from exc
        log.error("ray: work unit %d: %s; its unfinished trials are reported as errors", i, why)
        records = lost(unit.args, done, why)
        for r in records:
            tell(r)
        return done + records
