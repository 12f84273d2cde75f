"""The ``ray`` executor: a suite's work units as Ray tasks, on a local Ray runtime
(started here, stopped with the executor) or on an existing cluster (``address``:
``"auto"``, ``"HOST:6379"``, ``"ray://HOST:10001"``; docs/bench.md, "On a Ray
cluster"). A runtime this process already runs (``ray.init`` by the caller) is used
as it is.

Each task takes ``cores // workers`` of this machine's cores (at least 1) as its
``num_cpus`` and caps its math-library threads at that many, as the process pool's
workers do (:func:`~dfm2.eval.common.workers.limit_threads`); a local runtime gets
``workers`` tasks' worth of CPUs, so ``workers`` run at once.

Progress: each task puts its finished trials on a Ray queue (an actor, one per
executor, started before the first task) that the driver drains while it waits on
the tasks, so the callback sees every trial as it finishes, as with the process pool.

A lost worker (the process died, its node went down, it ran out of memory): the
work unit runs again from its start, once; its trials are deterministic, so the
retry repeats the trials the first attempt reported (not reported again) and carries
on from the one it was lost in, whose record notes the loss (``worker_lost``). A
unit lost twice gets the suite's ``lost`` records for its unfinished trials; the
other units are not affected. An exception a job raises is not a lost worker: it
fails the run, as with the process pool. A :meth:`RayExecutor.map` task (the
warehouse's calibration flights) lost twice fails the run.

Ray is an optional dependency (``pip install 'dfm2[ray]'``), imported only here and
only when an executor is made.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import os
import socket
import threading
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
WORKER_NICENESS = 0
"""Niceness of a local runtime's workers. Ray's default, 15, lets every other
process of the machine go first: on a loaded machine its trials ran 3-5 times
slower than the process pool's (docs/bench.md, "Executors")."""


def local_runtime_options(num_cpus: int) -> dict[str, Any]:
    """``ray.init`` options of a local runtime for trials: ``num_cpus`` CPUs, a small
    object store, workers at :data:`WORKER_NICENESS`, idle workers kept up to two
    beyond the CPUs (the progress queue's process and a spare: by default an idle
    worker beyond ``num_cpus`` is stopped after a second, and the next work unit
    starts a cold one, which loads its models again), no dashboard, worker output in
    Ray's log files (not mixed into the progress bar)."""
    return {
        "num_cpus": num_cpus,
        "object_store_memory": LOCAL_OBJECT_STORE_BYTES,
        "include_dashboard": False,
        "log_to_driver": False,
        "_system_config": {
            "worker_niceness": WORKER_NICENESS,
            "num_workers_soft_limit": num_cpus + 2,
        },
    }


def _ray() -> Any:
    try:
        import ray
    except ImportError:  # pragma: no cover - ray comes with dfm2[ray] (and [all])
        raise ValueError("executor: 'ray' needs ray (pip install 'dfm2[ray]')") from None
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

    def finish(self, results: list[Any], tell: Callable[[Any], None]) -> list[Any]:
        """The unit's results (noted) once its attempt returned; any trial progress has
        not seen yet (its report was lost on the way) is passed to ``tell`` now."""
        results = self.noted(results)
        for result in results[self.told :]:
            tell(result)
        self.told = max(self.told, len(results))
        return results

    def noted(self, results: list[Any]) -> list[Any]:
        """``results`` (the unit's trials in order) with the loss notes."""
        for k, note in self.notes.items():
            if k < len(results):
                results[k] = _with_note(results[k], note)
        return results


def check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Refuse a cluster ``address`` of the form ``HOST:PORT`` (or ``ray://HOST:PORT``)
    that does not accept a connection within ``timeout_s``, naming it (``ray.init``
    would retry for minutes); ``auto`` and other forms are left to Ray."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise ValueError(f"address: no Ray cluster answers at {address!r} ({exc})") from None


class RayExecutor:
    """Work units as Ray tasks (module docstring); use as a context manager. Several
    threads' runs may share it: their reports go through one queue, each to its run."""

    parallel = True

    def __init__(self, workers: int, pool_size: int | None = None, address: str | None = None):
        self.workers = max(1, int(workers))
        self.address = address
        self.threads = max(1, (os.cpu_count() or 1) // self.workers)
        self._owns_runtime = False
        self._queue: Any = None
        self._lock = threading.RLock()
        self._routes: dict[int, Callable[[int, int, int, Any], None]] = {}
        self._run_ids = itertools.count()

    def __enter__(self) -> RayExecutor:
        ray = _ray()
        if not ray.is_initialized():
            options: dict[str, Any] = {"log_to_driver": False}
            if self.address is None:
                options = local_runtime_options(self.workers * self.threads)
            else:
                check_reachable(self.address)
            try:
                ray.init(address=self.address, **options)
            except ConnectionError as exc:
                raise ValueError(f"address: no Ray cluster at {self.address!r} ({exc})") from None
            self._owns_runtime = True
        from ray.util.queue import Queue

        # one progress queue (an actor: a process of its own) for every run; waited
        # for here, so no trial's report waits on its start
        self._queue = Queue(actor_options={"num_cpus": 0})
        self._queue.qsize()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._queue is not None:
            self._queue.shutdown()
            self._queue = None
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

    def _drain(self) -> None:
        """Pass every queued report to its run's route."""
        with self._lock:
            n = self._queue.qsize()
            for (run, i, attempt), index, result in self._queue.get_nowait_batch(n) if n else []:
                route = self._routes.get(run)
                if route is not None:
                    route(i, attempt, index, result)

    def run(
        self,
        job: Callable[..., list[R]],
        jobs: Sequence[tuple[Any, ...]],
        progress: Callable[[R], None] | None = None,
        lost: Callable[[tuple[Any, ...], list[Any], str], list[Any]] | None = None,
    ) -> list[R]:
        """Every work unit's results (:class:`~dfm2.eval.common.executors.Executor`);
        a lost worker as in the module docstring."""
        if self._queue is None:
            raise RuntimeError("RayExecutor.run: use the executor inside a with block")
        ray = _ray()
        task = self._remote(_run_reporting, 0)  # retries are ours: a loss is noted
        run_id = next(self._run_ids)
        units = [_Unit(args) for args in jobs]
        pending: dict[Any, int] = {}
        results: list[R] = []

        def tell(result: Any) -> None:
            if progress is not None:
                progress(result)

        def route(i: int, attempt: int, index: int, result: Any) -> None:
            told = units[i].report(attempt, index, result)
            if told is not None:
                tell(told)

        def submit(i: int) -> None:
            key = (run_id, i, units[i].attempt)
            pending[task.remote(job, units[i].args, self._queue, key, self.threads)] = i

        with self._lock:
            self._routes[run_id] = route
        try:
            for i in range(len(units)):
                submit(i)
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                self._drain()
                for ref in ready:
                    i = pending.pop(ref)
                    try:
                        out = list(ray.get(ref))
                    except ray.exceptions.RayTaskError:
                        raise  # the job's own exception (as the process pool raises it)
                    except ray.exceptions.RayError as exc:
                        self._drain()
                        with self._lock:
                            results += self._lost(i, units[i], exc, submit, tell, lost)
                    else:
                        with self._lock:
                            results += units[i].finish(out, tell)
        finally:
            with self._lock:
                self._routes.pop(run_id, None)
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
