"""One stored row per :class:`DangerEntry`, the same in every SQL store (SQLite, PostgreSQL).

The embedding is a little-endian float32 byte string (4·D bytes), the cause centres a
little-endian float64 byte string with their row count ``n_centers`` (24·V bytes), the
field parameters and metadata JSON text; floats are IEEE doubles in both databases, so
a round trip is bit-exact. Column names are those of :data:`COLUMNS`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from dfm2.library.entry import DangerEntry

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

# columns read back as they are; the others are decoded (byte strings, JSON text)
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


def entry_to_row(entry: DangerEntry) -> tuple[Any, ...]:
    """One ``entries`` row (in :data:`COLUMNS` order) for ``entry``."""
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


def row_to_entry(row: Mapping[str, Any], embedding_dim: int) -> DangerEntry:
    """Inverse of :func:`entry_to_row` (``row`` by column name); raises ``ValueError``
    on a damaged row."""
    emb_blob, n_centers = bytes(row["embedding"]), row["n_centers"]
    centers_blob = bytes(row["centers"])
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
