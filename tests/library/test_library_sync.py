"""``sync``: robots' SQLite files and the fleet's PostgreSQL library merged both ways —
the union, the merge rule for an entry both changed, idempotence, a sync cut short."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from library_factories import DIM, ENCODER_ID, make_entries, make_entry, make_field

from pg_helpers import need_psycopg, sql

need_psycopg()

from dfm2.library import DangerEntry, LibraryMismatchError, SqliteLibraryStore  # noqa: E402
from dfm2.library.base import LibraryTransaction  # noqa: E402
from dfm2.library.merging import merge_entries, merged_count  # noqa: E402
from dfm2.library.pg_store import PostgresLibraryStore  # noqa: E402
from dfm2.library.sync import SyncReport, sync_stores  # noqa: E402

DRONE = "quadrotor"


def _robot(path: Path, entries: list[DangerEntry] = ()) -> SqliteLibraryStore:  # type: ignore[assignment]
    store = SqliteLibraryStore(path, ENCODER_ID, DIM, embodiment=DRONE)
    if entries:
        store.upsert(list(entries))
    return store


def _fleet(url: str) -> PostgresLibraryStore:
    return PostgresLibraryStore(url, ENCODER_ID, DIM, embodiment=DRONE)


def _sync(path: Path, url: str) -> SyncReport:
    with SqliteLibraryStore.open_existing(path) as robot, _fleet(url) as fleet:
        return sync_stores(robot, fleet)


def _by_id(store: SqliteLibraryStore | PostgresLibraryStore) -> dict[str, DangerEntry]:
    return {e.entry_id: e for e in store.load_all()}


def test_two_robots_sync_through_the_fleet_and_both_hold_the_union(
    pg_url: str, tmp_path: Path
) -> None:
    mine, theirs = make_entries(3, seed=1), make_entries(4, seed=2)
    a, b = tmp_path / "a.db", tmp_path / "b.db"
    _robot(a, mine).close()
    _robot(b, theirs).close()
    assert _sync(a, pg_url) == SyncReport(
        pushed=3, pulled=0, updated_fleet=0, updated_local=0, entries=3
    )
    assert _sync(b, pg_url) == SyncReport(
        pushed=4, pulled=3, updated_fleet=0, updated_local=0, entries=7
    )
    assert _sync(a, pg_url).pulled == 4
    union = {e.entry_id: e for e in mine + theirs}
    for path in (a, b):
        with SqliteLibraryStore.open_existing(path) as store:
            assert _by_id(store) == union
    with _fleet(pg_url) as fleet:
        assert _by_id(fleet) == union
    # idempotent: syncing again writes no entry on either side, the fleet's version stays
    version = sql(pg_url, "SELECT version FROM dfm2_libraries")
    for path in (a, b):
        assert not _sync(path, pg_url).changed
        with SqliteLibraryStore.open_existing(path) as store:
            assert _by_id(store) == union
    assert sql(pg_url, "SELECT version FROM dfm2_libraries") == version


def test_an_entry_both_robots_changed_offline_merges_by_the_rule(
    pg_url: str, tmp_path: Path
) -> None:
    fan = dataclasses.replace(make_entries(1, seed=3)[0], encounter_count=2, updated_at_s=1.8e9)
    a, b = tmp_path / "a.db", tmp_path / "b.db"
    _robot(a, [fan]).close()
    _sync(a, pg_url)
    _robot(b).close()
    _sync(b, pg_url)  # both robots and the fleet hold the fan, 2 encounters
    rng = np.random.default_rng(4)
    richer_field = make_field(rng, n_samples=fan.field.n_samples + 40)
    new_centres = rng.normal(size=(3, 3))
    with _robot(a) as store:  # offline: 3 more encounters, a better field
        store.upsert(
            [
                dataclasses.replace(
                    fan,
                    encounter_count=5,
                    field=richer_field,
                    cause_centers_m=new_centres,
                    updated_at_s=1.8e9 + 10,
                )
            ]
        )
    with _robot(b) as store:  # offline: 4 more encounters, a newer description
        store.upsert(
            [
                dataclasses.replace(
                    fan,
                    encounter_count=6,
                    description="pedestal fan by the door",
                    updated_at_s=1.8e9 + 20,
                )
            ]
        )
    assert _sync(a, pg_url).updated_fleet == 1
    assert _sync(b, pg_url) == SyncReport(
        pushed=0, pulled=0, updated_fleet=1, updated_local=1, entries=1
    )
    _sync(a, pg_url)
    with _robot(a) as sa, _robot(b) as sb, _fleet(pg_url) as fleet:
        (got_a,), (got_b,), (got_f,) = sa.load_all(), sb.load_all(), fleet.load_all()
    assert got_a == got_b == got_f
    assert got_f.encounter_count == 2 + 3 + 4  # each robot's new encounters count once
    assert got_f.description == "pedestal fan by the door"  # the newer description
    assert got_f.field == richer_field and np.array_equal(got_f.cause_centers_m, new_centres)
    assert (got_f.created_at_s, got_f.updated_at_s) == (fan.created_at_s, 1.8e9 + 20)


def test_merge_rule_is_deterministic_and_idempotent() -> None:
    rng = np.random.default_rng(5)
    old = make_entry(rng, 1, n_samples=10)
    a = dataclasses.replace(
        old, encounter_count=old.encounter_count + 2, updated_at_s=old.updated_at_s + 1
    )
    b = dataclasses.replace(
        old, description="other", field=make_field(rng, 30), updated_at_s=old.updated_at_s + 2
    )
    merged = merge_entries(a, b, old.encounter_count)
    assert merged.encounter_count == old.encounter_count + 2
    assert (merged.description, merged.field) == ("other", b.field)
    assert merge_entries(merged, merged, merged.encounter_count) is merged
    assert merge_entries(a, b, None).encounter_count == max(a.encounter_count, b.encounter_count)
    assert merged_count(local=3, fleet=9, base=5) == 9  # a side that lost counts takes the other
    with pytest.raises(ValueError, match="^entry_id: cannot merge two different entries"):
        merge_entries(a, make_entry(rng, 2), None)


class _CutShort(SqliteLibraryStore):
    """A real SQLite store whose ``fail_at``-th transaction raises on entry: a robot
    that died between the fleet's commit and its own."""

    fail_at = 0

    @contextmanager
    def transaction(self) -> Iterator[LibraryTransaction]:
        self.fail_at -= 1
        if self.fail_at == 0:
            raise OSError("power lost")
        with super().transaction() as tx:
            yield tx


def test_a_sync_cut_short_after_the_fleet_committed_counts_nothing_twice(
    pg_url: str, tmp_path: Path
) -> None:
    fan = dataclasses.replace(make_entries(1, seed=6)[0], encounter_count=2)
    a = tmp_path / "a.db"
    _robot(a, [fan]).close()
    _sync(a, pg_url)
    with _robot(a) as store:
        store.upsert(
            [dataclasses.replace(fan, encounter_count=5, updated_at_s=fan.updated_at_s + 1)]
        )
    robot = _CutShort.open_existing(a)
    robot.fail_at = 2  # the sync's first transaction runs, its last one never does
    with _fleet(pg_url) as fleet, pytest.raises(OSError, match="power lost"):
        sync_stores(robot, fleet)
    robot.close()
    with _fleet(pg_url) as fleet:
        assert fleet.load_all()[0].encounter_count == 5  # the fleet took the 3 new ones
    with _robot(a) as store:  # the robot meets the fan once more before it syncs again
        store.upsert(
            [dataclasses.replace(fan, encounter_count=6, updated_at_s=fan.updated_at_s + 2)]
        )
    _sync(a, pg_url)
    with _robot(a) as store, _fleet(pg_url) as fleet:
        assert store.load_all()[0].encounter_count == fleet.load_all()[0].encounter_count == 6


def test_stores_of_different_spaces_or_embodiments_do_not_sync(pg_url: str, tmp_path: Path) -> None:
    with (
        SqliteLibraryStore(
            tmp_path / "g.db", ENCODER_ID, DIM, embodiment="wheeled robot"
        ) as ground,
        _fleet(pg_url) as fleet,
        pytest.raises(LibraryMismatchError, match=r"^fleet: .*'quadrotor'.*'wheeled robot'"),
    ):
        sync_stores(ground, fleet)
    with (
        _robot(tmp_path / "a.db") as robot,
        pytest.raises(ValueError, match=r"^db: postgresql://.* cannot keep a sync ledger"),
        _fleet(pg_url) as fleet,
    ):
        sync_stores(fleet, robot)
