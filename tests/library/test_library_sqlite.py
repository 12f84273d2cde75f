"""SqliteLibraryStore: exact round trip, atomic batches, refusal of foreign files."""

from __future__ import annotations

import dataclasses
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from library_factories import DIM, ENCODER_ID, make_entries, make_entry, stored

from dfm2.library import (
    LibraryCorruptError,
    LibraryMismatchError,
    LibrarySchemaError,
    SqliteLibraryStore,
)


def test_round_trip_is_exact(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    entries = make_entries(25, seed=7)
    entries.append(make_entry(np.random.default_rng(8), 99, fitted=False, n_voxels=0))
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        store.upsert(entries)
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        loaded = store.load_all()
    assert len(loaded) == len(entries)
    for got, want in zip(loaded, entries, strict=True):
        assert got == want
        assert got.embedding.dtype == np.float32
        assert got.embedding.tobytes() == want.embedding.tobytes()
        assert got.cause_centers_m.dtype == np.float64
        assert got.cause_centers_m.shape == want.cause_centers_m.shape
        assert got.cause_centers_m.tobytes() == want.cause_centers_m.tobytes()
        assert got.field == want.field
        assert (got.created_at_s, got.updated_at_s) == (want.created_at_s, want.updated_at_s)
        assert (got.label, got.metadata) == (want.label, want.metadata)
    assert loaded[-1].field is None
    assert loaded[-1].cause_centers_m.shape == (0, 3)


def test_file_settings(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        store.upsert(make_entries(2, seed=0))
        # per-connection setting: the WAL is fsynced at every commit
        assert store._conn.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    conn = sqlite3.connect(db)
    try:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        meta = dict(conn.execute("SELECT key, value FROM meta"))
        assert meta == {"schema_version": "1", "encoder_id": ENCODER_ID, "embedding_dim": str(DIM)}
        blob, n, centers = conn.execute(
            "SELECT embedding, n_centers, centers FROM entries ORDER BY rowid"
        ).fetchone()
        assert len(blob) == 4 * DIM
        assert len(centers) == 24 * n
    finally:
        conn.close()


def test_upsert_replaces_in_place_and_delete(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    entries = make_entries(4, seed=1)
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        store.upsert(entries)
        changed = dataclasses.replace(entries[1], description="moved fan", encounter_count=9)
        store.upsert([changed])
        assert store.delete(entries[2].entry_id) is True
        assert store.delete("no-such-id") is False
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        assert store.load_all() == [entries[0], changed, entries[3]]


def test_batch_with_a_bad_entry_writes_nothing(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    good = make_entries(3, seed=2)
    bad = make_entry(np.random.default_rng(3), 50, dim=DIM + 1)
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        store.upsert(good[:1])
        with pytest.raises(LibraryMismatchError, match=r"entries\[2\]\.embedding"):
            store.upsert([good[1], good[2], bad])
        assert store.load_all() == good[:1]


def test_error_mid_batch_rolls_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import dfm2.library.sqlite_store as sqlite_store

    db = tmp_path / "lib.db"
    entries = make_entries(6, seed=4)
    real = sqlite_store.entry_to_row
    calls = []

    def failing(entry):  # type: ignore[no-untyped-def]
        calls.append(entry.entry_id)
        if len(calls) == 3:
            raise RuntimeError("disk on fire")
        return real(entry)

    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        store.upsert(entries[:2])
        monkeypatch.setattr(sqlite_store, "entry_to_row", failing)
        with pytest.raises(RuntimeError, match="disk on fire"):
            store.upsert(entries[2:])
        monkeypatch.undo()
        assert store.load_all() == entries[:2]
        store.upsert(entries[2:])  # the connection is still usable
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        assert store.load_all() == entries


def test_mismatched_encoder_is_refused(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    SqliteLibraryStore(db, ENCODER_ID, DIM).close()
    with pytest.raises(LibraryMismatchError) as info:
        SqliteLibraryStore(db, "siglip/so400m", DIM)
    msg = str(info.value)
    assert msg.startswith("encoder_id")
    assert repr(ENCODER_ID) in msg and "'siglip/so400m'" in msg


def test_mismatched_dimension_is_refused(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    SqliteLibraryStore(db, ENCODER_ID, DIM).close()
    with pytest.raises(LibraryMismatchError) as info:
        SqliteLibraryStore(db, ENCODER_ID, 512)
    msg = str(info.value)
    assert msg.startswith("embedding_dim")
    assert f"embedding_dim={DIM}" in msg and "embedding_dim=512" in msg


def test_random_bytes_are_reported_corrupt(tmp_path: Path) -> None:
    db = tmp_path / "noise.db"
    db.write_bytes(np.random.default_rng(0).bytes(8192))
    with pytest.raises(LibraryCorruptError, match=str(db)):
        SqliteLibraryStore(db, ENCODER_ID, DIM)
    with pytest.raises(LibraryCorruptError, match=str(db)):
        SqliteLibraryStore.open_existing(db)
    assert db.read_bytes() == np.random.default_rng(0).bytes(8192)  # left untouched


def test_foreign_sqlite_database_is_refused(tmp_path: Path) -> None:
    db = tmp_path / "other.db"
    conn = sqlite3.connect(db)
    with conn:
        conn.execute("CREATE TABLE users (name TEXT)")
    conn.close()
    with pytest.raises(LibraryCorruptError, match="something else"):
        SqliteLibraryStore(db, ENCODER_ID, DIM)


def test_newer_schema_version_is_refused(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    SqliteLibraryStore(db, ENCODER_ID, DIM).close()
    conn = sqlite3.connect(db)
    with conn:
        conn.execute("UPDATE meta SET value = '7' WHERE key = 'schema_version'")
    conn.close()
    with pytest.raises(LibrarySchemaError, match="schema_version 7"):
        SqliteLibraryStore(db, ENCODER_ID, DIM)


def test_damaged_row_is_reported_corrupt(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        store.upsert(make_entries(2, seed=5))
    conn = sqlite3.connect(db)
    with conn:
        conn.execute("UPDATE entries SET embedding = x'00ff' WHERE rowid = 2")
    conn.close()
    with (
        SqliteLibraryStore(db, ENCODER_ID, DIM) as store,
        pytest.raises(LibraryCorruptError, match="embedding"),
    ):
        store.load_all()


@pytest.mark.parametrize(
    ("sql", "name"),
    [
        ("created_at_s = -5.0", "created_at_s"),
        ("metadata_json = '{\"a\": 1, '", "Expecting"),  # truncated JSON text
        ("field_json = '{\"extra\": 1}'", "extra: unknown key in field params"),
    ],
)
def test_a_row_is_validated_like_an_import(tmp_path: Path, sql: str, name: str) -> None:
    db = tmp_path / "lib.db"
    entries = stored(db, make_entries(2, seed=5))
    with sqlite3.connect(db) as conn:
        conn.execute(f"UPDATE entries SET {sql} WHERE rowid = 2")
    conn.close()
    damaged = rf"entry '{entries[1].entry_id}' is damaged.*{name}"
    with (
        SqliteLibraryStore(db, ENCODER_ID, DIM) as store,
        pytest.raises(LibraryCorruptError, match=damaged),
    ):
        store.load_all()


def test_open_existing_reads_meta(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    entries = make_entries(3, seed=6)
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        store.upsert(entries)
    with SqliteLibraryStore.open_existing(db) as store:
        assert (store.encoder_id, store.embedding_dim) == (ENCODER_ID, DIM)
        assert store.load_all() == entries
    with pytest.raises(FileNotFoundError, match="nope.db"):
        SqliteLibraryStore.open_existing(tmp_path / "nope.db")
    assert not (tmp_path / "nope.db").exists()


def test_bad_arguments_and_closed_store(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="^embedding_dim"):
        SqliteLibraryStore(tmp_path / "a.db", ENCODER_ID, 0)
    with pytest.raises(ValueError, match="^encoder_id"):
        SqliteLibraryStore(tmp_path / "a.db", "", DIM)
    with pytest.raises(ValueError, match="^path"):
        SqliteLibraryStore(tmp_path / "missing-dir" / "a.db", ENCODER_ID, DIM)
    store = SqliteLibraryStore(tmp_path / "a.db", ENCODER_ID, DIM)
    store.close()
    store.close()
    with pytest.raises(ValueError, match="closed"):
        store.load_all()
