"""PostgresLibraryStore on a real throwaway server: exact round trip, namespaces, schema
versions and migrations, transactions, errors naming the URL, the same top-k as SQLite."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from library_factories import DIM, ENCODER_ID, check_others_committed, make_entries, make_entry

from dfm2.library import (
    DangerLibrary,
    LibraryCorruptError,
    LibraryMismatchError,
    LibrarySchemaError,
    SqliteLibraryStore,
)
from dfm2.library.locations import open_existing_store, open_store
from pg_helpers import need_psycopg, sql

psycopg = need_psycopg()

from dfm2.library.migrations import migrate  # noqa: E402
from dfm2.library.pg_connect import list_namespaces  # noqa: E402
from dfm2.library.pg_schema import MIGRATIONS, SCHEMA_VERSION  # noqa: E402
from dfm2.library.pg_store import PostgresLibraryStore  # noqa: E402
from dfm2.library.rows import COLUMNS, entry_to_row  # noqa: E402

DRONE = "quadrotor"


def _store(url: str, embodiment: str = DRONE, **kw: object) -> PostgresLibraryStore:
    return PostgresLibraryStore(url, ENCODER_ID, DIM, embodiment=embodiment, **kw)  # type: ignore[arg-type]


def test_round_trip_is_exact_and_keeps_insertion_order(pg_url: str) -> None:
    entries = make_entries(25, seed=7)
    entries.append(make_entry(np.random.default_rng(8), 99, fitted=False, n_voxels=0))
    with _store(pg_url) as store:
        store.upsert(entries)
    with _store(pg_url) as store:
        loaded = store.load_all()
        assert loaded == entries  # DangerEntry equality is bit-exact on every array
        assert all(
            a.embedding.tobytes() == b.embedding.tobytes()
            for a, b in zip(loaded, entries, strict=True)
        )
        assert loaded[-1].field is None and loaded[-1].cause_centers_m.shape == (0, 3)
        changed = dataclasses.replace(entries[3], description="moved fan", encounter_count=9)
        store.upsert([changed])  # replaced in place: same position
        assert store.delete(entries[0].entry_id) and not store.delete("no-such-entry")
        assert store.load_all() == [*entries[1:3], changed, *entries[4:]]


def test_namespaces_keep_one_embodiments_entries_from_another(pg_url: str) -> None:
    fan = make_entries(1, seed=1)[0]
    with _store(pg_url) as drone, _store(pg_url, "wheeled robot") as ground:
        drone.upsert([fan])
        assert ground.load_all() == []
        wheeled = DangerLibrary(ENCODER_ID, DIM, ground)
        assert wheeled.match(fan.embedding, k=3) == [[]]
        assert DangerLibrary(ENCODER_ID, DIM, drone).match(fan.embedding, k=1)[0][0].entry == fan
        assert drone.store_id != ground.store_id
    spaces = list_namespaces(pg_url)
    assert [(s.embodiment, s.encoder_id, s.embedding_dim, s.entries) for s in spaces] == [
        (DRONE, ENCODER_ID, DIM, 1),
        ("wheeled robot", ENCODER_ID, DIM, 0),
    ]
    with pytest.raises(ValueError, match=r"2 libraries fit .*--embodiment"):
        open_existing_store(pg_url)
    with open_existing_store(pg_url, embodiment=DRONE, read_only=True) as store:
        assert store.load_all() == [fan]
    with pytest.raises(LibraryMismatchError, match=r"^embedding_dim: .*stores embedding_dim=16"):
        PostgresLibraryStore(pg_url, ENCODER_ID, DIM + 1, embodiment=DRONE)
    with pytest.raises(ValueError, match="^embodiment: the fleet library .* namespaced"):
        open_store(pg_url, ENCODER_ID, DIM)


def test_a_fresh_database_gets_every_migration_in_order(pg_url: str) -> None:
    with _store(pg_url) as store:
        assert store.schema_version == SCHEMA_VERSION == 2
    rows = sql(pg_url, "SELECT version, description FROM dfm2_schema ORDER BY version")
    assert rows == [(m.version, m.description) for m in MIGRATIONS]


def test_a_v1_database_is_migrated_and_keeps_its_entries(pg_url: str) -> None:
    entry = make_entries(1, seed=3)[0]
    with psycopg.connect(pg_url, autocommit=True) as conn:  # what a v1 dfm2 left behind
        with conn.transaction():
            conn.execute(
                "CREATE TABLE dfm2_schema (version integer PRIMARY KEY, description text NOT "
                "NULL, applied_at timestamptz NOT NULL DEFAULT now())"
            )
            migrate(
                MIGRATIONS,
                conn,
                0,
                "v1",
                lambda m: conn.execute("INSERT INTO dfm2_schema VALUES (%s, %s)", (m.version, "")),
                target=1,
            )
        lib = conn.execute(
            "INSERT INTO dfm2_libraries (embodiment, encoder_id, embedding_dim) "
            "VALUES (%s, %s, %s) RETURNING library_id",
            (DRONE, ENCODER_ID, DIM),
        ).fetchone()[0]
        conn.execute(
            f"INSERT INTO dfm2_entries (library_id, {', '.join(COLUMNS)}) "
            f"VALUES (%s, {', '.join(['%s'] * len(COLUMNS))})",
            (lib, *entry_to_row(entry)),
        )
    assert sql(pg_url, "SELECT to_regclass('dfm2_sync_receipts') IS NULL") == [(True,)]
    with open_existing_store(pg_url, read_only=True) as old:  # read as it is, not migrated
        assert old.schema_version == 1 and old.load_all() == [entry]
    with _store(pg_url) as store:
        assert store.schema_version == 2
        assert store.load_all() == [entry]
    assert sql(pg_url, "SELECT version FROM dfm2_schema ORDER BY version") == [(1,), (2,)]
    assert sql(pg_url, "SELECT to_regclass('dfm2_sync_receipts') IS NOT NULL") == [(True,)]


def test_a_newer_schema_is_refused_naming_the_url(pg_url: str) -> None:
    _store(pg_url).close()
    sql(pg_url, "INSERT INTO dfm2_schema (version, description) VALUES (7, 'future')")
    with pytest.raises(LibrarySchemaError, match=r"^url: postgresql://.* schema_version 7"):
        _store(pg_url)


def test_others_committed_and_rollback(pg_url: str) -> None:
    check_others_committed(_store(pg_url), _store(pg_url))


def test_a_writer_that_cannot_get_the_lock_fails_naming_the_url(pg_url: str) -> None:
    holder = _store(pg_url)
    waiter = DangerLibrary(ENCODER_ID, DIM, _store(pg_url, timeout_s=0.3))
    entry = make_entries(1, seed=4)[0]
    with holder.transaction() as tx:
        with pytest.raises(ValueError, match=r"^url: cannot write library .*'quadrotor'.*0.3 s"):
            waiter.add(entry)
        tx.upsert(make_entries(2, seed=5))
    assert len(waiter) == 0
    assert waiter.add(entry) is entry and len(waiter) == 3  # took in the holder's two
    holder.close()
    waiter.close()


def test_bad_urls_and_lost_connections_are_errors_naming_the_url(pg_url: str) -> None:
    secret_url = pg_url.replace("dfm2@", "dfm2:hunter2@").replace("/test_", "/missing_")
    with pytest.raises(ValueError, match=r"^url: cannot connect .*dfm2:\*\*\*@/missing_") as err:
        _store(secret_url)
    assert "hunter2" not in str(err.value)
    with pytest.raises(ValueError, match=r"^library: mysql://db/x has an unknown scheme 'mysql'"):
        open_store("mysql://db/x", ENCODER_ID, DIM, embodiment=DRONE)
    with pytest.raises(
        ValueError, match=r"^url: postgresql://.*colour=red is not a PostgreSQL URL"
    ):
        _store(pg_url + "&colour=red")
    store = _store(pg_url)
    store.upsert(make_entries(2, seed=6))
    sql(
        pg_url,
        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
        "WHERE application_name = 'dfm2' AND pid <> pg_backend_pid()",
    )
    with pytest.raises(ValueError, match=r"^url: cannot read library postgresql://"):
        store.load_all()
    assert len(store.load_all()) == 2  # the next call reconnects
    read_only = open_existing_store(pg_url, read_only=True)
    with pytest.raises(ValueError, match=r"^url: cannot write library .*read-only"):
        read_only.upsert(make_entries(1, seed=7))
    read_only.close()
    store.close()
    with pytest.raises(ValueError, match="closed"):
        store.load_all()


def test_a_damaged_row_is_reported_naming_the_entry(pg_url: str) -> None:
    entries = make_entries(2, seed=5)
    with _store(pg_url) as store:
        store.upsert(entries)
    sql(
        pg_url,
        "UPDATE dfm2_entries SET embedding = '\\x00ff' WHERE entry_id = %s",
        (entries[1].entry_id,),
    )
    with (
        _store(pg_url) as store,
        pytest.raises(LibraryCorruptError, match=rf"entry '{entries[1].entry_id}'.*embedding"),
    ):
        store.load_all()


def test_a_reader_decodes_only_the_rows_written_since_it_last_read(pg_url: str) -> None:
    entries = make_entries(4, seed=8)
    with _store(pg_url) as writer, _store(pg_url) as reader:
        writer.upsert(entries)
        first = reader.load_all()
        assert first == entries
        changed = dataclasses.replace(entries[2], description="moved", encounter_count=7)
        writer.upsert([changed])
        writer.delete(entries[0].entry_id)
        second = reader.load_all()
        assert second == [entries[1], changed, entries[3]]
        assert second[0] is first[1] and second[2] is first[3]  # not fetched again
        assert second[1] is not first[2]
        versions = sql(pg_url, "SELECT entry_id, written_version FROM dfm2_entries ORDER BY seq")
        assert versions == [
            (entries[1].entry_id, 1),
            (changed.entry_id, 2),
            (entries[3].entry_id, 1),
        ]


def test_top_k_matches_the_sqlite_store_on_the_same_entries(pg_url: str, tmp_path: Path) -> None:
    rng = np.random.default_rng(21)
    kinds = ("tracking_error", "cov_trace")
    entries = [
        make_entry(rng, i, signal_kind=kinds[i % 2], n_voxels=1, fitted=i % 4 != 0)
        for i in range(400)
    ]
    queries = np.vstack([entries[5].embedding, rng.normal(size=(30, DIM))])
    with (
        SqliteLibraryStore(tmp_path / "lib.db", ENCODER_ID, DIM) as lite,
        _store(pg_url) as fleet,
    ):
        lite.upsert(entries)
        fleet.upsert(entries)
        a, b = DangerLibrary(ENCODER_ID, DIM, lite), DangerLibrary(ENCODER_ID, DIM, fleet)
        assert a.entry_ids == b.entry_ids
        for kind in (None, "cov_trace"):
            got_a = a.match(queries, k=7, signal_kind=kind)
            got_b = b.match(queries, k=7, signal_kind=kind)
            assert [[(m.entry.entry_id, m.similarity) for m in row] for row in got_a] == [
                [(m.entry.entry_id, m.similarity) for m in row] for row in got_b
            ]
            assert all(len(row) == 7 for row in got_b)
        top = b.match(entries[5].embedding, k=1)[0][0]
        assert top.entry == entries[5] and top.similarity == pytest.approx(1.0, abs=1e-6)
