"""Worker processes of the benchmarks: a spawn-context pool whose workers exit with
the parent, results collected while progress reports stream in, and the mean ± std
summary of a metric.

"spawn", not fork: the parent may already hold torch / OpenMP threads (the MiniLM
encoder), and a forked child of a threaded process can deadlock.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

import numpy as np


def exit_with_parent(parent_pid: int, poll_s: float = 2.0) -> None:
    """Worker initializer: a daemon thread ends this process once ``parent_pid`` is
    gone (a killed ``dfm2 bench`` must not leave workers flying missions)."""

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


@contextlib.contextmanager
def spawn_pool(workers: int) -> Iterator[tuple[ProcessPoolExecutor, Any]]:
    """(pool, queue): ``workers`` spawned processes that exit with this one, and a
    manager queue the jobs put their per-trial progress reports on."""
    context = multiprocessing.get_context("spawn")
    with (
        context.Manager() as manager,
        ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=exit_with_parent,
            initargs=(os.getpid(),),
        ) as pool,
    ):
        yield pool, manager.Queue()


def collect(
    futures: Iterable[Future], queue: Any, progress: Callable[[Any], None] | None
) -> list[Any]:
    """The concatenated list results of ``futures``, passing every report on
    ``queue`` to ``progress`` while they run. A lost manager only stops the
    progress reports, never the results."""
    results: list[Any] = []
    pending = set(futures)
    live = True
    while pending:
        done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
        live = live and _drain(queue, progress)
        for fut in done:
            results += fut.result()
    if live:
        _drain(queue, progress)
    return results


def _drain(queue: Any, progress: Callable[[Any], None] | None) -> bool:
    """Pass the queued reports on; False once the manager is gone."""
    try:
        while not queue.empty():
            report = queue.get()
            if progress is not None:
                progress(report)
    except (OSError, EOFError):
        return False
    return True


def finite_stat(values: Sequence[float]) -> dict[str, float]:
    """{"mean", "std"} of the finite values (NaN for both when there are none)."""
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": float("nan"), "std": float("nan")}
    return {"mean": float(v.mean()), "std": float(v.std())}
