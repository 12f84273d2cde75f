"""Layout of the SQLite danger library and its migrations (schema version 2).

Kept apart from :mod:`dfm2.library.sqlite_store` so the store module holds only the
opening / transaction logic; the row codec is :mod:`dfm2.library.rows`.

- v1: ``meta(key, value)`` (``schema_version``, ``encoder_id``, ``embedding_dim``)
  and ``entries`` (one row per entry, columns :data:`dfm2.library.rows.COLUMNS`).
- v2: the sync ledger — ``sync_base`` (per fleet store and entry, the encounter count
  the fleet already holds of this file's) and ``sync_pending`` (a sync that started
  and did not finish) — and ``meta.store_id``, the file's own id (a uuid). An
  ``embodiment`` meta row binds the file to one kind of robot once one is named.
"""

from __future__ import annotations

import sqlite3
import uuid

from dfm2.library.migrations import Migration
from dfm2.library.rows import COLUMNS


def _v1(conn: sqlite3.Connection) -> None:
    conn.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
    conn.execute(
        """CREATE TABLE entries (
            entry_id TEXT PRIMARY KEY,
            description TEXT NOT NULL,
            label TEXT,
            encoder_id TEXT NOT NULL,
            signal_kind TEXT NOT NULL,
            embedding BLOB NOT NULL,
            n_centers INTEGER NOT NULL,
            centers BLOB NOT NULL,
            field_json TEXT,
            created_at_s REAL NOT NULL,
            updated_at_s REAL NOT NULL,
            encounter_count INTEGER NOT NULL,
            metadata_json TEXT NOT NULL
        )"""
    )


def _v2(conn: sqlite3.Connection) -> None:
    conn.execute(
        """CREATE TABLE sync_base (
            peer_id TEXT NOT NULL,
            entry_id TEXT NOT NULL,
            synced_count INTEGER NOT NULL,
            PRIMARY KEY (peer_id, entry_id)
        )"""
    )
    conn.execute(
        """CREATE TABLE sync_pending (
            peer_id TEXT PRIMARY KEY,
            sync_id TEXT NOT NULL,
            counts_json TEXT NOT NULL
        )"""
    )
    conn.execute("INSERT INTO meta (key, value) VALUES ('store_id', ?)", (uuid.uuid4().hex,))


MIGRATIONS: tuple[Migration[sqlite3.Connection], ...] = (
    Migration(1, "meta and entries", _v1),
    Migration(2, "sync ledger (sync_base, sync_pending) and the file's store_id", _v2),
)
SCHEMA_VERSION = len(MIGRATIONS)

SET_META_SQL = (
    "INSERT INTO meta (key, value) VALUES (?, ?) "
    "ON CONFLICT(key) DO UPDATE SET value = excluded.value"
)

UPSERT_SQL = (
    f"INSERT INTO entries ({', '.join(COLUMNS)}) VALUES ({', '.join('?' * len(COLUMNS))}) "
    "ON CONFLICT(entry_id) DO UPDATE SET " + ", ".join(f"{c} = excluded.{c}" for c in COLUMNS[1:])
)
