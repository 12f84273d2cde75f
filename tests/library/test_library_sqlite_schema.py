"""The SQLite library's schema versions: a v1 file is migrated to v2 and keeps its
entries; a file is bound to one embodiment; the factory picks the store by location."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from library_factories import DIM, ENCODER_ID, make_entries

from dfm2.library import DangerLibrary, LibraryMismatchError, SqliteLibraryStore
from dfm2.library.locations import open_existing_store, open_library, open_store, url_scheme
from dfm2.library.rows import COLUMNS, entry_to_row
from dfm2.library.sqlite_schema import MIGRATIONS, SCHEMA_VERSION


def _v1_file(path: Path, entries: list) -> None:
    """A library as a v1 dfm2 wrote it: meta (3 keys) and entries, nothing else."""
    conn = sqlite3.connect(path)
    with conn:
        MIGRATIONS[0].apply(conn)
        conn.executemany(
            "INSERT INTO meta VALUES (?, ?)",
            [("schema_version", "1"), ("encoder_id", ENCODER_ID), ("embedding_dim", str(DIM))],
        )
        conn.executemany(
            f"INSERT INTO entries ({', '.join(COLUMNS)}) VALUES ({', '.join('?' * len(COLUMNS))})",
            [entry_to_row(e) for e in entries],
        )
    conn.close()


def _meta(path: Path) -> dict[str, str]:
    conn = sqlite3.connect(path)
    try:
        return dict(conn.execute("SELECT key, value FROM meta"))
    finally:
        conn.close()


def test_a_v1_file_is_read_as_it_is_and_migrated_when_opened_to_write(tmp_path: Path) -> None:
    db = tmp_path / "old.db"
    entries = make_entries(3, seed=2)
    _v1_file(db, entries)
    before = db.read_bytes()
    with SqliteLibraryStore.open_existing(db, read_only=True) as store:
        assert store.load_all() == entries
    assert db.read_bytes() == before  # a read-only open migrates nothing
    with SqliteLibraryStore.open_existing(db, embodiment="quadrotor") as store:
        assert store.load_all() == entries
        with store.transaction() as tx:
            assert tx.sync_base("fleet") == {} and tx.pending_sync("fleet") is None
    meta = _meta(db)
    assert meta["schema_version"] == str(SCHEMA_VERSION) == "2"
    assert meta["embodiment"] == "quadrotor" and len(meta["store_id"]) == 32
    with SqliteLibraryStore.open_existing(db) as store:  # a second open changes nothing
        assert store.store_id == meta["store_id"] and store.embodiment == "quadrotor"
    assert _meta(db) == meta


def test_a_file_is_bound_to_one_embodiment(tmp_path: Path) -> None:
    db = tmp_path / "drone.db"
    SqliteLibraryStore(db, ENCODER_ID, DIM).close()  # no embodiment named yet
    assert "embodiment" not in _meta(db)
    with SqliteLibraryStore(db, ENCODER_ID, DIM, embodiment="quadrotor") as store:
        assert store.embodiment == "quadrotor"  # the first one named binds it
    with pytest.raises(
        LibraryMismatchError,
        match=r"^embodiment: library .*drone.db holds .*"
        r"'quadrotor' but embodiment='wheeled robot'",
    ):
        SqliteLibraryStore(db, ENCODER_ID, DIM, embodiment="wheeled robot")
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:  # unnamed: takes the file's
        assert store.embodiment == "quadrotor"
    with pytest.raises(ValueError, match="^embodiment: .* surrounding spaces"):
        SqliteLibraryStore(db, ENCODER_ID, DIM, embodiment=" quadrotor")


def test_the_factory_picks_the_store_by_location(tmp_path: Path) -> None:
    assert url_scheme("postgresql://h/db") == "postgresql" and url_scheme("a/b.db") is None
    db = tmp_path / "robot.db"
    entries = make_entries(2, seed=3)
    with open_library(db, ENCODER_ID, DIM, embodiment="quadrotor") as library:
        assert isinstance(library.store, SqliteLibraryStore) and not library.following
        for entry in entries:
            library.add(entry)
    with open_existing_store(db, read_only=True) as store:
        assert store.load_all() == entries and store.embodiment == "quadrotor"
    with pytest.raises(ValueError, match="^encoder_id: library .* stores encoder_id="):
        open_existing_store(db, encoder_id="other/v1")
    with (
        open_store(db, ENCODER_ID, DIM) as store,
        pytest.raises(ValueError, match="does not announce other writers' changes"),
    ):
        DangerLibrary(ENCODER_ID, DIM, store).follow()
