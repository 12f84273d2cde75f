"""Worker processes of the benchmarks: a spawn-context pool whose workers exit with
the parent, results collected while progress reports stream in, and the mean ± std
summary of a metric.

"spawn", not fork: the parent may already hold torch / OpenMP threads (the MiniLM
encoder), and a forked child of a threaded process can deadlock.

Each worker gets its share of the cores for its math libraries' thread pools
(OpenBLAS / MKL / OpenMP / torch: cores // workers, at least 1). Left alone, every
worker starts one thread per core, and on a fully loaded machine their spinning
threads fight over the cores: two workers on two cores ran a dfm2 trial in 25 s of
wall time each against 15 s with one thread each, with identical results (tested
on seeded trials; docs/bench.md).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

import numpy as np

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def limit_threads(n_threads: int) -> None:
    """Cap this process's math-library thread pools at ``n_threads``: the environment
    for libraries loaded later (torch reads ``OMP_NUM_THREADS`` on import) and, via
    threadpoolctl, the BLAS / OpenMP pools already loaded (NumPy's)."""
    from threadpoolctl import threadpool_limits

    n = max(1, int(n_threads))
    for name in THREAD_VARIABLES:
        os.environ[name] = str(n)
    threadpool_limits(n)
    torch = sys.modules.get("torch")
    if torch is not None:  # imported already: its own pool ignores the environment now
        torch.set_num_threads(n)


def init_worker(parent_pid: int, n_threads: int) -> None:
    """Worker initializer: exit with the parent (:func:`exit_with_parent`) and use
    ``n_threads`` math-library threads (:func:`limit_threads`)."""
    limit_threads(n_threads)
    exit_with_parent(parent_pid)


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
    """(pool, manager): ``workers`` spawned processes that exit with this one, each
    with its share of the cores for math-library threads, and a manager whose queues
    (``manager.Queue()``, one per run) the jobs put their per-trial progress reports on."""
    context = multiprocessing.get_context("spawn")
    n_threads = max(1, (os.cpu_count() or 1) // max(1, workers))
    with (
        context.Manager() as manager,
        ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=init_worker,
            initargs=(os.getpid(), n_threads),
        ) as pool,
    ):
        yield pool, manager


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
