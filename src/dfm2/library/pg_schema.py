"""Layout of the PostgreSQL fleet library and its migrations (schema version 2).

One database holds the libraries of a whole fleet, one per namespace
(embodiment, encoder_id). Tables (all prefixed ``dfm2_``, so the database may hold
other things too):

- ``dfm2_schema(version, description, applied_at)``: one row per applied migration;
  the schema version is the largest.
- v1: ``dfm2_meta(key, value)`` (``fleet_id``: the database's own uuid),
  ``dfm2_libraries`` (one row per namespace: ``library_id``, ``embodiment``,
  ``encoder_id``, ``embedding_dim`` and ``version``, bumped by every committed write:
  writers lock this row ``FOR UPDATE`` first, which serialises them per namespace) and
  ``dfm2_entries`` (one row per entry: ``library_id``, the columns of
  :data:`dfm2.library.rows.COLUMNS` as ``bytea`` / ``double precision`` / ``text``, and
  ``seq``, the first-insertion order).
- v2: ``dfm2_sync_receipts`` (one row per robot sync taken in, see
  :mod:`dfm2.library.sync`), an index on ``(library_id, seq)`` for ordered loads, and
  ``dfm2_entries.written_version``: the namespace version whose transaction last wrote
  the row (0 for rows from v1), so a reader re-decodes only the rows written since it
  last read (a row is rewritten only by a transaction that bumps the version).

Every write transaction ends with ``pg_notify('dfm2_library', '<library_id> <version>')``,
which PostgreSQL delivers to the listeners when (and only if) it commits.
"""

from __future__ import annotations

import uuid
from typing import Any

from dfm2.library.migrations import Migration
from dfm2.library.rows import COLUMNS

NOTIFY_CHANNEL = "dfm2_library"
# one advisory lock serialises schema creation and migrations across processes
MIGRATION_LOCK_KEY = 0x64666D32  # "dfm2"

CREATE_VERSION_TABLE_SQL = """CREATE TABLE IF NOT EXISTS dfm2_schema (
    version integer PRIMARY KEY,
    description text NOT NULL,
    applied_at timestamptz NOT NULL DEFAULT now()
)"""


def _v1(conn: Any) -> None:
    conn.execute("CREATE TABLE dfm2_meta (key text PRIMARY KEY, value text NOT NULL)")
    conn.execute("INSERT INTO dfm2_meta (key, value) VALUES ('fleet_id', %s)", (uuid.uuid4().hex,))
    conn.execute(
        """CREATE TABLE dfm2_libraries (
            library_id serial PRIMARY KEY,
            embodiment text NOT NULL,
            encoder_id text NOT NULL,
            embedding_dim integer NOT NULL CHECK (embedding_dim > 0),
            version bigint NOT NULL DEFAULT 0,
            created_at timestamptz NOT NULL DEFAULT now(),
            UNIQUE (embodiment, encoder_id)
        )"""
    )
    conn.execute(
        """CREATE TABLE dfm2_entries (
            library_id integer NOT NULL REFERENCES dfm2_libraries ON DELETE CASCADE,
            entry_id text NOT NULL,
            seq bigserial NOT NULL,
            description text NOT NULL,
            label text,
            encoder_id text NOT NULL,
            signal_kind text NOT NULL,
            embedding bytea NOT NULL,
            n_centers integer NOT NULL,
            centers bytea NOT NULL,
            field_json text,
            created_at_s double precision NOT NULL,
            updated_at_s double precision NOT NULL,
            encounter_count integer NOT NULL,
            metadata_json text NOT NULL,
            PRIMARY KEY (library_id, entry_id)
        )"""
    )


def _v2(conn: Any) -> None:
    conn.execute(
        """CREATE TABLE dfm2_sync_receipts (
            sync_id text PRIMARY KEY,
            library_id integer NOT NULL REFERENCES dfm2_libraries ON DELETE CASCADE,
            peer_id text NOT NULL,
            applied_at timestamptz NOT NULL DEFAULT now()
        )"""
    )
    conn.execute("CREATE INDEX dfm2_entries_order ON dfm2_entries (library_id, seq)")
    conn.execute("ALTER TABLE dfm2_entries ADD COLUMN written_version bigint NOT NULL DEFAULT 0")


MIGRATIONS: tuple[Migration[Any], ...] = (
    Migration(1, "fleet meta, namespaced libraries and entries", _v1),
    Migration(2, "sync receipts; entries indexed in insertion order, with written_version", _v2),
)
SCHEMA_VERSION = len(MIGRATIONS)

SELECT_VERSIONS_SQL = (
    "SELECT entry_id, written_version FROM dfm2_entries WHERE library_id = %s ORDER BY seq"
)
SELECT_ENTRIES_SQL = (
    f"SELECT written_version, {', '.join(COLUMNS)} FROM dfm2_entries "
    "WHERE library_id = %s AND entry_id = ANY(%s)"
)
# a v1 database read as it is (read-only): no written_version, every row decoded
SELECT_ALL_V1_SQL = (
    f"SELECT seq AS written_version, {', '.join(COLUMNS)} FROM dfm2_entries "
    "WHERE library_id = %s ORDER BY seq"
)
_WRITTEN = ("written_version", *COLUMNS)
UPSERT_SQL = (
    f"INSERT INTO dfm2_entries (library_id, {', '.join(_WRITTEN)}) "
    f"VALUES (%s, {', '.join(['%s'] * len(_WRITTEN))}) "
    "ON CONFLICT (library_id, entry_id) DO UPDATE SET "
    + ", ".join(f"{c} = EXCLUDED.{c}" for c in _WRITTEN if c != "entry_id")
)
