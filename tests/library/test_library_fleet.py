"""A fleet on one PostgreSQL library: many writer processes lose no merge, and a running
process hears a fleet-mate's new entry within a second (LISTEN/NOTIFY)."""

from __future__ import annotations

import multiprocessing
import time

import pytest
from library_factories import (
    DIM,
    ENCODER_ID,
    assert_same_as_sequential,
    base_fan,
    make_entries,
    merge_all,
    run_writers,
)

from pg_helpers import need_psycopg, sql

need_psycopg()

from dfm2.library import DangerLibrary  # noqa: E402
from dfm2.library.locations import open_library  # noqa: E402
from dfm2.library.pg_store import PostgresLibraryStore  # noqa: E402

N_PROCESSES = 8
N_MERGES = 100  # per process
DRONE = "quadrotor"


def _store(url: str, **kw: object) -> PostgresLibraryStore:
    return PostgresLibraryStore(url, ENCODER_ID, DIM, embodiment=DRONE, **kw)  # type: ignore[arg-type]


def _merge_worker(url: str, writer: int) -> None:
    """A spawned robot: its own connection and library on ``url``, N_MERGES merges."""
    with DangerLibrary(ENCODER_ID, DIM, _store(url, timeout_s=120.0)) as library:
        merge_all(library, writer, N_MERGES)


@pytest.mark.slow
def test_eight_processes_merging_into_one_entry_lose_no_merge(pg_url: str) -> None:
    with _store(pg_url) as store:
        store.upsert([base_fan()])
    run_writers(_merge_worker, pg_url, N_PROCESSES)
    with _store(pg_url) as store:
        (got,) = store.load_all()
    assert got.encounter_count == 1 + N_PROCESSES * N_MERGES == 801
    assert_same_as_sequential(got, N_PROCESSES, N_MERGES)
    # every merge was one committed write: the namespace's version counts them
    assert sql(pg_url, "SELECT version FROM dfm2_libraries") == [(1 + N_PROCESSES * N_MERGES,)]


def _follower(url: str, wanted: str, ready: object, seen: object) -> None:
    """A second agent's process: follows the fleet library and reports (wall clock)
    when ``wanted`` arrives in its cache."""
    library = open_library(url, ENCODER_ID, DIM, embodiment=DRONE, follow=False)

    def changed() -> None:
        if wanted in library:
            seen.put(time.time())  # type: ignore[attr-defined]

    subscription = library.follow(changed)
    ready.put(subscription.wait_ready(30.0))  # type: ignore[attr-defined]
    time.sleep(30.0)  # the parent ends the process once it has heard


def test_a_second_process_sees_a_new_entry_within_a_second(pg_url: str) -> None:
    entry = make_entries(1, seed=12)[0]
    with _store(pg_url):  # the schema and namespace exist before the follower starts
        pass
    ctx = multiprocessing.get_context("spawn")
    ready, seen = ctx.Queue(), ctx.Queue()
    proc = ctx.Process(target=_follower, args=(pg_url, entry.entry_id, ready, seen))
    proc.start()
    try:
        assert ready.get(timeout=120) is True
        with DangerLibrary(ENCODER_ID, DIM, _store(pg_url)) as writer:
            t_add = time.time()
            writer.add(entry)
        heard = seen.get(timeout=10)
        latency_s = heard - t_add
        assert latency_s < 1.0, f"heard after {latency_s:.3f} s"
        print(f"new entry seen by the second process {1e3 * latency_s:.1f} ms after add()")
    finally:
        proc.kill()
        proc.join(timeout=30)


def test_a_following_library_takes_in_changes_and_skips_its_own(pg_url: str) -> None:
    first, second = make_entries(2, seed=13)
    heard: list[int] = []
    follower = DangerLibrary(ENCODER_ID, DIM, _store(pg_url))
    sub = follower.follow(lambda: heard.append(len(follower)))
    assert follower.following and sub.wait_ready(10.0)
    with DangerLibrary(ENCODER_ID, DIM, _store(pg_url)) as mate:
        mate.add(first)
        deadline = time.monotonic() + 5.0
        while first.entry_id not in follower and time.monotonic() < deadline:
            time.sleep(0.01)
        assert follower.entry_ids == (first.entry_id,)
        calls = len(heard)
        follower.add(second)  # its own write is not news to it
        time.sleep(0.3)
        assert len(heard) == calls
        mate.remove(first.entry_id)
        deadline = time.monotonic() + 5.0
        while first.entry_id in follower and time.monotonic() < deadline:
            time.sleep(0.01)
        assert follower.entry_ids == (second.entry_id,)
    follower.close()
    assert not follower.following
    with open_library(pg_url, ENCODER_ID, DIM, embodiment=DRONE) as agents_library:
        assert agents_library.following  # a fleet URL: follows by default
        assert agents_library.entry_ids == (second.entry_id,)
