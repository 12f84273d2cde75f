"""Danger library stored in one SQLite file (stdlib ``sqlite3``).

Layout (schema version 1):

- ``meta(key TEXT PRIMARY KEY, value TEXT)``: ``schema_version``, ``encoder_id``,
  ``embedding_dim``. A file is bound to one feature space for life.
- ``entries``: one row per :class:`DangerEntry`. The embedding is a little-endian
  float32 BLOB (4·D bytes), the cause centres a little-endian float64 BLOB with
  their row count ``n_centers`` (24·V bytes), field params and metadata JSON text.
  Float columns are SQLite REALs (IEEE doubles), so a round trip is bit-exact.

Durability: ``journal_mode=WAL`` with ``synchronous=FULL`` — the WAL is fsynced
at every commit, so a committed batch survives even power loss; library writes
happen once per anomaly event, so the cost is irrelevant. Every write runs in one
explicit ``BEGIN IMMEDIATE … COMMIT`` transaction (rolled back on any error), so a
batch is atomic and a crash mid-batch leaves the previous state intact.

Several writers: ``BEGIN IMMEDIATE`` takes SQLite's write lock before anything is
read, so a read-modify-write inside one :meth:`SqliteLibraryStore.transaction` sees
every other writer's committed rows and no one commits until it is done (the others
wait up to ``timeout_s`` for the lock). ``PRAGMA data_version`` tells a transaction
whether another connection committed since this store last read or wrote
(:attr:`LibraryTransaction.others_committed`), so a cache over the store re-reads
only when it must. A store opened ``read_only`` uses a ``mode=ro`` connection and
never writes a byte of the file.
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from os import PathLike
from pathlib import Path

from dfm2.library.base import (
    LibraryCorruptError,
    LibraryMismatchError,
    LibrarySchemaError,
    LibraryStore,
    LibraryTransaction,
    checked_space,
)
from dfm2.library.entry import DangerEntry
from dfm2.library.sqlite_schema import (
    COLUMNS,
    CREATE_SQL,
    SCHEMA_VERSION,
    UPSERT_SQL,
    entry_to_row,
    row_to_entry,
)
from dfm2.perception.base import FixedFeatureSpace


class SqliteLibraryStore(FixedFeatureSpace, LibraryStore):
    """A :class:`LibraryStore` in one SQLite file, bound to one feature space.

    Opening a new (or empty) file creates the schema for ``encoder_id`` /
    ``embedding_dim``; opening an existing one checks them against what it stores.

    Raises
    ------
    LibraryMismatchError: the file stores another encoder id or embedding dim.
    LibrarySchemaError: the file has a schema version this code does not know.
    LibraryCorruptError: the file is not SQLite, is damaged, or is another app's DB.
    ValueError: bad arguments, or the file cannot be accessed (locked, permissions).

    The connection may be used from several threads (calls are serialised by a lock).
    """

    def __init__(
        self,
        path: str | PathLike[str],
        encoder_id: str,
        embedding_dim: int,
        *,
        timeout_s: float = 5.0,
    ) -> None:
        encoder_id, dim = checked_space(encoder_id, embedding_dim)
        self._open(Path(path), encoder_id, dim, timeout_s)

    @classmethod
    def open_existing(
        cls, path: str | PathLike[str], *, timeout_s: float = 5.0, read_only: bool = False
    ) -> SqliteLibraryStore:
        """Open an existing library, reading its encoder id and dimension from the file;
        ``read_only``: never write to it (no journal-mode switch, no schema; a write
        raises), for commands that only look."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"library database not found: {p}")
        store = cls.__new__(cls)
        store._open(p, None, None, timeout_s, read_only=read_only)
        return store

    # -- opening -------------------------------------------------------------------------

    def _open(
        self,
        path: Path,
        encoder_id: str | None,
        dim: int | None,
        timeout_s: float,
        *,
        read_only: bool = False,
    ) -> None:
        self._path = path
        self._lock = threading.Lock()
        self._conn: sqlite3.Connection | None = None
        self._seen_version: int | None = None  # data_version at the last read or write
        if path.is_dir():
            raise ValueError(f"path: {path} is a directory, expected a library file")
        if not path.parent.is_dir():
            raise ValueError(f"path: directory {path.parent} does not exist")
        target, uri = str(path), False
        if read_only:
            target, uri = f"{path.resolve().as_uri()}?mode=ro", True
        try:
            conn = sqlite3.connect(
                target, timeout=timeout_s, isolation_level=None, check_same_thread=False, uri=uri
            )
        except sqlite3.Error as exc:
            raise ValueError(f"path: cannot open library database {path} ({exc})") from None
        conn.row_factory = sqlite3.Row
        try:
            if not read_only:
                conn.execute("PRAGMA journal_mode=WAL")
                conn.execute("PRAGMA synchronous=FULL")
            status = conn.execute("PRAGMA quick_check").fetchone()[0]
            if status != "ok":
                raise LibraryCorruptError(f"path: {path} failed integrity check ({status})")
            meta = self._read_meta(conn)
            if meta is None:
                meta = self._create_schema(conn, encoder_id, dim)
            self._encoder_id, self._dim = self._check_meta(meta, encoder_id, dim)
        except sqlite3.OperationalError as exc:
            conn.close()
            raise ValueError(f"path: cannot access library database {path} ({exc})") from None
        except sqlite3.DatabaseError as exc:
            conn.close()
            raise LibraryCorruptError(
                f"path: {path} is not a readable danger library database ({exc})"
            ) from None
        except BaseException:
            conn.close()
            raise
        self._conn = conn

    @staticmethod
    def _read_meta(conn: sqlite3.Connection) -> dict[str, str] | None:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "meta" not in tables:
            return None
        return {r[0]: r[1] for r in conn.execute("SELECT key, value FROM meta")}

    def _create_schema(
        self, conn: sqlite3.Connection, encoder_id: str | None, dim: int | None
    ) -> dict[str, str]:
        if encoder_id is None or dim is None:
            raise LibraryCorruptError(f"path: {self._path} is not a danger library (no meta table)")
        conn.execute("BEGIN IMMEDIATE")
        try:
            meta = self._read_meta(conn)  # another process may have created it meanwhile
            if meta is None:
                if conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]:
                    raise LibraryCorruptError(
                        f"path: {self._path} is an SQLite database of something else "
                        "(it has tables but no danger-library meta table)"
                    )
                for sql in CREATE_SQL:
                    conn.execute(sql)
                meta = {
                    "schema_version": str(SCHEMA_VERSION),
                    "encoder_id": encoder_id,
                    "embedding_dim": str(dim),
                }
                conn.executemany("INSERT INTO meta (key, value) VALUES (?, ?)", meta.items())
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
        return meta

    def _check_meta(
        self, meta: dict[str, str], encoder_id: str | None, dim: int | None
    ) -> tuple[str, int]:
        try:
            version = int(meta["schema_version"])
            stored_enc = meta["encoder_id"]
            stored_dim = int(meta["embedding_dim"])
        except (KeyError, ValueError) as exc:
            raise LibraryCorruptError(
                f"path: {self._path} has a damaged meta table ({exc})"
            ) from None
        if version != SCHEMA_VERSION:
            raise LibrarySchemaError(
                f"path: {self._path} has library schema_version {version}; this dfm2 "
                f"reads schema_version {SCHEMA_VERSION} only (newer files need a newer dfm2)"
            )
        if encoder_id is not None and stored_enc != encoder_id:
            raise LibraryMismatchError(
                f"encoder_id: library {self._path} stores encoder_id={stored_enc!r} "
                f"(embedding_dim={stored_dim}) but encoder_id={encoder_id!r} was requested"
            )
        if dim is not None and stored_dim != dim:
            raise LibraryMismatchError(
                f"embedding_dim: library {self._path} stores embedding_dim={stored_dim} "
                f"(encoder_id={stored_enc!r}) but embedding_dim={dim} was requested"
            )
        return stored_enc, stored_dim

    # -- LibraryStore ---------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The library file."""
        return self._path

    def _live_conn(self) -> sqlite3.Connection:
        if self._conn is None:
            raise ValueError(f"store: the library store at {self._path} is closed")
        return self._conn

    @contextmanager
    def _transaction(self, begin: str = "BEGIN IMMEDIATE") -> Iterator[sqlite3.Connection]:
        """``begin … COMMIT``, rolled back on any exception; SQLite errors mapped."""
        with self._lock:
            conn = self._live_conn()
            try:
                conn.execute(begin)
                try:
                    yield conn
                except BaseException:
                    if conn.in_transaction:  # SQLite may have rolled back already
                        conn.execute("ROLLBACK")
                    raise
                conn.execute("COMMIT")
            except sqlite3.OperationalError as exc:
                what = "read" if begin == "BEGIN" else "write"
                raise ValueError(f"path: cannot {what} library {self._path} ({exc})") from None
            except sqlite3.DatabaseError as exc:
                raise LibraryCorruptError(f"path: {self._path} is damaged ({exc})") from None

    @staticmethod
    def _data_version(conn: sqlite3.Connection) -> int:
        return int(conn.execute("PRAGMA data_version").fetchone()[0])

    def _select_all(self, conn: sqlite3.Connection) -> list[DangerEntry]:
        rows = conn.execute(f"SELECT {', '.join(COLUMNS)} FROM entries ORDER BY rowid").fetchall()
        entries = []
        for row in rows:
            try:
                entries.append(row_to_entry(row, self._dim))
            except ValueError as exc:
                raise LibraryCorruptError(
                    f"path: {self._path}: entry {row['entry_id']!r} is damaged ({exc})"
                ) from None
        return entries

    def load_all(self) -> list[DangerEntry]:
        with self._transaction("BEGIN") as conn:  # one read snapshot: rows and version
            entries = self._select_all(conn)
            self._seen_version = self._data_version(conn)
        return entries

    @contextmanager
    def transaction(self) -> Iterator[LibraryTransaction]:
        """One ``BEGIN IMMEDIATE`` transaction: it waits (up to ``timeout_s``) until no
        other writer holds the file, reads and writes through the yielded handle, and
        commits when the block ends (rolls back if it raises). A read-only store
        refuses with ``ValueError`` naming the path."""
        with self._transaction() as conn:
            version = self._data_version(conn)
            yield _SqliteTransaction(self, conn, others_committed=version != self._seen_version)
            self._seen_version = version  # own commits do not change data_version

    def close(self) -> None:
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    def __enter__(self) -> SqliteLibraryStore:
        return self

    def __repr__(self) -> str:
        return (
            f"SqliteLibraryStore({str(self._path)!r}, encoder_id={self._encoder_id!r}, "
            f"embedding_dim={self._dim})"
        )


class _SqliteTransaction(LibraryTransaction):
    """The handle :meth:`SqliteLibraryStore.transaction` yields (valid inside its block)."""

    def __init__(
        self, store: SqliteLibraryStore, conn: sqlite3.Connection, *, others_committed: bool
    ) -> None:
        self._store = store
        self._conn = conn
        self._others_committed = others_committed

    @property
    def others_committed(self) -> bool:
        return self._others_committed

    def load_all(self) -> list[DangerEntry]:
        return self._store._select_all(self._conn)

    def upsert(self, entries: Sequence[DangerEntry]) -> None:
        if isinstance(entries, DangerEntry) or not isinstance(entries, Sequence):
            raise ValueError("entries: expected a sequence of DangerEntry")
        for i, entry in enumerate(entries):
            self._store.check_entry(entry, f"entries[{i}]")
        for entry in entries:
            self._conn.execute(UPSERT_SQL, entry_to_row(entry))

    def delete(self, entry_id: str) -> bool:
        cur = self._conn.execute("DELETE FROM entries WHERE entry_id = ?", (entry_id,))
        return cur.rowcount > 0
