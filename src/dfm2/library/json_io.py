"""JSON export / import of a danger library (portable, human-readable, exact).

File layout::

    {"schema_version": 1, "encoder_id": "...", "embedding_dim": D,
     "entries": [DangerEntry.to_dict(), ...]}

Floats are written with Python's shortest round-trip repr, so float32 embeddings
and float64 centres / field parameters come back bit-for-bit.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

from dfm2._files import write_text_atomic
from dfm2._parse import loads_json
from dfm2.library.base import LibraryMismatchError, LibrarySchemaError, check_feature_space
from dfm2.library.entry import DangerEntry

JSON_SCHEMA_VERSION = 1
_TOP_KEYS = ("schema_version", "encoder_id", "embedding_dim", "entries")


@dataclass(frozen=True)
class LibraryDump:
    """The contents of a library JSON file."""

    encoder_id: str
    embedding_dim: int
    entries: list[DangerEntry]


def library_to_json_dict(
    encoder_id: str, embedding_dim: int, entries: Iterable[DangerEntry]
) -> dict[str, Any]:
    """The JSON-serialisable export of a library; refuses entries of another space."""
    items = list(entries)
    for i, entry in enumerate(items):
        check_feature_space(entry, encoder_id, embedding_dim, f"entries[{i}]")
    return {
        "schema_version": JSON_SCHEMA_VERSION,
        "encoder_id": encoder_id,
        "embedding_dim": int(embedding_dim),
        "entries": [entry.to_dict() for entry in items],
    }


def write_library_json(
    path: str | PathLike[str],
    encoder_id: str,
    embedding_dim: int,
    entries: Iterable[DangerEntry],
) -> Path:
    """Write the export atomically (:func:`dfm2._files.write_text_atomic`: temporary
    file + rename, never over a device, pipe or directory); returns the path."""
    target = Path(path)
    if not target.parent.is_dir():
        raise ValueError(f"path: directory {target.parent} does not exist")
    text = json.dumps(library_to_json_dict(encoder_id, embedding_dim, entries), indent=1)
    return write_text_atomic(target, text)


def read_library_json(path: str | PathLike[str]) -> LibraryDump:
    """Read and validate a library export; every error is a ``ValueError`` naming the file.

    A missing file raises ``FileNotFoundError``.
    """
    source = Path(path)
    try:
        text = source.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{source}: not a UTF-8 text file ({exc})") from None
    try:
        data = loads_json(text)  # nesting past MAX_NESTING_DEPTH is a JSONDecodeError
    except json.JSONDecodeError as exc:
        raise ValueError(f"{source}: malformed JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a JSON object, got {type(data).__name__}")
    for key in _TOP_KEYS:
        if key not in data:
            raise ValueError(f"{source}: missing key {key!r}")
    unknown = sorted(str(k) for k in data if k not in _TOP_KEYS)
    if unknown:
        raise ValueError(
            f"{source}: unknown key {unknown[0]!r} (unknown: {unknown}; known: {list(_TOP_KEYS)})"
        )
    version = data["schema_version"]
    if isinstance(version, bool) or not isinstance(version, int) or version != JSON_SCHEMA_VERSION:
        raise LibrarySchemaError(
            f"{source}: schema_version {version!r} is not supported "
            f"(this dfm2 reads {JSON_SCHEMA_VERSION})"
        )
    encoder_id, dim, raw = data["encoder_id"], data["embedding_dim"], data["entries"]
    if not isinstance(encoder_id, str) or not encoder_id.strip():
        raise ValueError(f"{source}: encoder_id must be a non-empty string, got {encoder_id!r}")
    if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
        raise ValueError(f"{source}: embedding_dim must be a positive int, got {dim!r}")
    if not isinstance(raw, list):
        raise ValueError(f"{source}: entries must be a list, got {type(raw).__name__}")
    entries: list[DangerEntry] = []
    seen: set[str] = set()
    for i, item in enumerate(raw):
        try:
            entry = DangerEntry.from_dict(item)
            check_feature_space(entry, encoder_id, dim, "entry")
        except LibraryMismatchError as exc:
            raise LibraryMismatchError(f"{source}: entries[{i}]: {exc}") from None
        except ValueError as exc:
            raise ValueError(f"{source}: entries[{i}]: {exc}") from None
        if entry.entry_id in seen:
            raise ValueError(f"{source}: entries[{i}]: duplicate entry_id {entry.entry_id!r}")
        seen.add(entry.entry_id)
        entries.append(entry)
    return LibraryDump(encoder_id=encoder_id, embedding_dim=dim, entries=entries)
