"""Row layout of the SQLite danger library (schema version 1) and its codec.

Kept apart from :mod:`dfm2.library.sqlite_store` so the store module holds only the
opening / transaction logic. See that module's docstring for the layout.
"""

from __future__ import annotations

import json
import sqlite3
from typing import Any

import numpy as np

from dfm2.library.entry import DangerEntry

SCHEMA_VERSION = 1

COLUMNS = (
    "entry_id",
    "description",
    "label",
    "encoder_id",
    "signal_kind",
    "embedding",
    "n_centers",
    "centers",
    "field_json",
    "created_at_s",
    "updated_at_s",
    "encounter_count",
    "metadata_json",
)

# columns read back as they are; the others are decoded (BLOBs, JSON text)
_PLAIN_COLUMNS = (
    "entry_id",
    "description",
    "label",
    "encoder_id",
    "signal_kind",
    "created_at_s",
    "updated_at_s",
    "encounter_count",
)

CREATE_SQL = (
    "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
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
    )""",
)

UPSERT_SQL = (
    f"INSERT INTO entries ({', '.join(COLUMNS)}) VALUES ({', '.join('?' * len(COLUMNS))}) "
    "ON CONFLICT(entry_id) DO UPDATE SET " + ", ".join(f"{c} = excluded.{c}" for c in COLUMNS[1:])
)


def entry_to_row(entry: DangerEntry) -> tuple[Any, ...]:
    """One ``entries`` row (in ``COLUMNS`` order) for ``entry``."""
    return (
        entry.entry_id,
        entry.description,
        entry.label,
        entry.encoder_id,
        entry.signal_kind,
        np.ascontiguousarray(entry.embedding, dtype="<f4").tobytes(),
        entry.n_voxels,
        np.ascontiguousarray(entry.cause_centers_m, dtype="<f8").tobytes(),
        None if entry.field is None else json.dumps(entry.field.to_dict()),
        float(entry.created_at_s),
        float(entry.updated_at_s),  # type: ignore[arg-type]
        int(entry.encounter_count),
        json.dumps(entry.metadata),
    )


def row_to_entry(row: sqlite3.Row, embedding_dim: int) -> DangerEntry:
    """Inverse of :func:`entry_to_row`; raises ``ValueError`` on a damaged row."""
    emb_blob, n_centers, centers_blob = row["embedding"], row["n_centers"], row["centers"]
    if len(emb_blob) != 4 * embedding_dim:
        raise ValueError(f"embedding: blob has {len(emb_blob)} bytes, expected {4 * embedding_dim}")
    if n_centers < 0 or len(centers_blob) != 24 * n_centers:
        raise ValueError(f"centers: blob has {len(centers_blob)} bytes for {n_centers} centres")
    field_json = row["field_json"]
    return DangerEntry.from_dict(
        {k: row[k] for k in _PLAIN_COLUMNS}
        | {
            "embedding": np.frombuffer(emb_blob, dtype="<f4").astype(np.float32),
            "cause_centers_m": np.frombuffer(centers_blob, dtype="<f8").reshape(n_centers, 3),
            "field": None if field_json is None else json.loads(field_json),
            "metadata": json.loads(row["metadata_json"]),
        }
    )
