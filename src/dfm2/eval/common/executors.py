"""What runs a suite's work units, chosen by name (a suite config's ``executor``,
``dfm2 bench --executor``):

* ``process`` (default, :class:`ProcessExecutor`) — this process (``workers <= 1``)
  or a spawned pool of worker processes on this machine (:mod:`.workers`);
* ``ray`` (:mod:`dfm2.eval.common.ray_executor`) — Ray tasks on a local Ray runtime,
  or on an existing cluster (``address``; docs/bench.md, "On a Ray cluster").

Every executor keeps the suites' contract: ``map(fn, *iterables)`` and
``run(job, jobs, progress, lost)``, where a job is one work unit
``job(*args, report=callback) -> list[result]`` that runs whole in one process and
reports each finished trial. Results do not depend on the executor: each work unit
is deterministic. A suite opens its executor with :func:`open_executor`, so it never
knows which one runs; :func:`shared_executor` keeps one open across several runs (a
sweep's cells), and :func:`register_executor` adds one.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from dfm2.agent.registry import Registry
from dfm2.eval.common.workers import collect, spawn_pool

R = TypeVar("R")

LostJob = Callable[[tuple[Any, ...], list[Any], str], list[Any]]
"""``lost(args, done, reason)``: the trial records of the work unit ``args`` whose
worker was lost for good — one per trial of it not in ``done`` (the results it
reported before), the first of them the trial it was lost in; ``reason`` says how."""


class Executor(Protocol):
    """Runs work units; a context manager (its workers live inside the ``with``).
    parallel: whether several threads may call :meth:`run` at once (several runs
    sharing the workers, e.g. a sweep's cells)."""

    parallel: bool

    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc: object) -> None: ...

    def map(self, fn: Callable[..., R], *iterables: Sequence[Any]) -> list[R]:
        """``[fn(*args) for args in zip(*iterables)]``, in order."""
        ...

    def run(
        self,
        job: Callable[..., list[R]],
        jobs: Sequence[tuple[Any, ...]],
        progress: Callable[[R], None] | None = None,
        lost: LostJob | None = None,
    ) -> list[R]:
        """Every work unit's results, ``job(*args, report=...)`` for each ``args`` of
        ``jobs`` (in any order); ``progress`` gets each trial's result once, as it
        finishes; ``lost`` makes the records of a unit whose worker is lost for good
        (an executor that cannot survive a lost worker fails the run instead)."""
        ...


@dataclass(frozen=True)
class ExecutorKind:
    """One registered executor. factory: ``factory(workers, pool_size, address)`` →
    an :class:`Executor` (``pool_size``: processes worth starting, at most
    ``workers``; None: ``workers``); takes_address: whether it runs on a cluster that
    ``address`` names; requires: the module it needs installed (None: nothing)."""

    factory: Callable[[int, int | None, str | None], Executor]
    takes_address: bool = False
    requires: str | None = None


class ProcessExecutor:
    """Runs a suite's work units in this process (``workers <= 1``) or in a spawned
    pool of ``pool_size`` processes (default ``workers``) that exit with this one
    (:func:`~dfm2.eval.common.workers.spawn_pool`). A worker that dies breaks the
    pool and fails the run (``lost`` is not used). With a pool, runs may share it from
    several threads (each has its own progress queue); without, they run here."""

    def __init__(self, workers: int, pool_size: int | None = None, address: None = None) -> None:
        if address is not None:
            raise ValueError(f"address: the process executor runs on this machine, got {address!r}")
        self.workers = int(workers)
        self.pool_size = max(1, pool_size if pool_size is not None else self.workers)
        self._stack = contextlib.ExitStack()
        self._pool: Any = None
        self._manager: Any = None

    @property
    def parallel(self) -> bool:
        """Whether there is a pool that several threads' runs may share."""
        return self._pool is not None

    def __enter__(self) -> ProcessExecutor:
        if self.workers > 1:
            self._pool, self._manager = self._stack.enter_context(spawn_pool(self.pool_size))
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
        lost: LostJob | None = None,
    ) -> list[R]:
        """Every work unit's results (:meth:`Executor.run`)."""
        if self._pool is None:
            results: list[R] = []
            for args in jobs:
                results += job(*args, report=progress)
            return results
        queue = self._manager.Queue()
        futures = [self._pool.submit(_queued_job, job, args, queue) for args in jobs]
        return collect(futures, queue, progress)


def _queued_job(job: Callable[..., list[R]], args: tuple[Any, ...], queue: Any) -> list[R]:
    def report(result: R) -> None:
        with contextlib.suppress(OSError, EOFError):  # progress channel gone: keep working
            queue.put(result)

    return job(*args, report=report)


_RAY_MODULE = "dfm2.eval.common.ray_executor"


def _ray_executor(workers: int, pool_size: int | None, address: str | None) -> Executor:
    """The ``ray`` executor, its module imported only when one is made."""
    return importlib.import_module(_RAY_MODULE).RayExecutor(workers, pool_size, address)


EXECUTORS: Registry[ExecutorKind] = Registry(
    "executor",
    {
        "process": ExecutorKind(ProcessExecutor),
        "ray": ExecutorKind(_ray_executor, takes_address=True, requires="ray"),
    },
    kind="executor",
    arg="kind",
    expected="an ExecutorKind",
    accepts=lambda v: isinstance(v, ExecutorKind),
    hint=" (add one with register_executor)",
)
"""The executors by name."""


def register_executor(name: str, kind: ExecutorKind, *, overwrite: bool = False) -> None:
    """Make ``kind`` selectable as ``executor = name`` (``--executor NAME``)."""
    EXECUTORS.add(name, kind, overwrite=overwrite)


def check_executor(config: Any) -> None:
    """Refuse a suite config whose ``executor`` is unknown or not installed, or whose
    ``address`` is not a non-empty string for an executor that takes one, naming the
    field (a config without these fields runs on the process executor)."""
    name = getattr(config, "executor", "process")
    kind = EXECUTORS.lookup(name)
    if kind.requires is not None and importlib.util.find_spec(kind.requires) is None:
        raise ValueError(
            f"executor: {name!r} needs the {kind.requires} package "
            f"(pip install 'dfm2[{kind.requires}]')"
        )
    address = getattr(config, "address", None)
    if address is None:
        return
    if not isinstance(address, str) or not address.strip():
        raise ValueError(
            f"address: must be a non-empty string like 'auto' or 'HOST:6379', got {address!r}"
        )
    if not kind.takes_address:
        takers = sorted(n for n, k in EXECUTORS.items() if k.takes_address)
        raise ValueError(
            f"address: the {name!r} executor runs on this machine only; a cluster "
            f"address needs executor {' or '.join(map(repr, takers))}"
        )


_shared: dict[tuple[str, str | None], Executor] = {}


@contextlib.contextmanager
def shared_executor(name: str, workers: int, address: str | None = None) -> Iterator[Executor]:
    """One executor ``name`` kept open for several runs (a sweep's cells): inside the
    ``with``, :func:`open_executor` of a config with this executor and address hands
    out this one (its workers, and whatever they have loaded, stay warm) instead of
    opening its own."""
    kind = EXECUTORS.lookup(name)
    with kind.factory(workers, None, address) as executor:
        key = (name, address)
        _shared[key] = executor
        try:
            yield executor
        finally:
            del _shared[key]


def open_executor(config: Any, pool_size: int | None = None) -> AbstractContextManager[Executor]:
    """The executor a suite ``config`` names (``executor``, default ``process``; its
    ``workers`` and ``address``), to use as a context manager: the one
    :func:`shared_executor` keeps open, if any, else a new one of ``pool_size``."""
    name = getattr(config, "executor", "process")
    address = getattr(config, "address", None)
    shared = _shared.get((name, address))
    if shared is not None:
        return contextlib.nullcontext(shared)
    return EXECUTORS.lookup(name).factory(config.workers, pool_size, address)
