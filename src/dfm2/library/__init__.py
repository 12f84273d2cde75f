"""The danger library Ω_t (§IV-A, §IV-D): remembered adversities — cause embedding,
signal, disturbance field and cause voxels — matched by cosine similarity and
persisted in SQLite."""

from dfm2.library.base import (
    LibraryCorruptError,
    LibraryMismatchError,
    LibrarySchemaError,
    LibraryStore,
    LibraryTransaction,
    check_feature_space,
)
from dfm2.library.danger_library import DangerLibrary, Match
from dfm2.library.entry import DangerEntry
from dfm2.library.json_io import (
    JSON_SCHEMA_VERSION,
    LibraryDump,
    library_to_json_dict,
    read_library_json,
    write_library_json,
)
from dfm2.library.sqlite_schema import SCHEMA_VERSION
from dfm2.library.sqlite_store import SqliteLibraryStore

__all__ = [
    "JSON_SCHEMA_VERSION",
    "SCHEMA_VERSION",
    "DangerEntry",
    "DangerLibrary",
    "LibraryCorruptError",
    "LibraryDump",
    "LibraryMismatchError",
    "LibrarySchemaError",
    "LibraryStore",
    "LibraryTransaction",
    "Match",
    "SqliteLibraryStore",
    "check_feature_space",
    "library_to_json_dict",
    "read_library_json",
    "write_library_json",
]
