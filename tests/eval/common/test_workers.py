"""Bench workers use their share of the cores for math-library threads."""

from __future__ import annotations

import os

from dfm2.eval.common.workers import THREAD_VARIABLES, spawn_pool


def _thread_settings() -> tuple[dict[str, str], list[int]]:
    from threadpoolctl import threadpool_info

    env = {name: os.environ.get(name, "") for name in THREAD_VARIABLES}
    return env, [int(pool["num_threads"]) for pool in threadpool_info()]


def test_each_worker_gets_its_share_of_the_cores() -> None:
    workers = 2
    share = max(1, (os.cpu_count() or 1) // workers)
    with spawn_pool(workers) as (pool, _manager):
        env, pools = pool.submit(_thread_settings).result(timeout=120)
    assert env == {name: str(share) for name in THREAD_VARIABLES}
    assert pools and all(n <= share for n in pools)  # NumPy's BLAS, already loaded
