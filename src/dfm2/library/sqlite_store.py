"""Danger library stored in one SQLite file (stdlib ``sqlite3``).

Layout and migrations: :mod:`dfm2.library.sqlite_schema` (schema version 2; a v1
file is migrated when it is first opened for writing, read as it is by a read-only
store). The file is bound to one feature space (``encoder_id``, ``embedding_dim``)
for life, and to one embodiment once one is named (a file written before
embodiments existed takes the first one a writer names).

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

import json
import sqlite3
import threading
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from os import PathLike
from pathlib import Path

from dfm2.library.base import (
    ConnectionTransaction,
    LibraryCorruptError,
    LibraryMismatchError,
    LibraryStore,
    LibraryTransaction,
    PendingSync,
    SyncLedger,
    check_embodiment,
    checked_embodiment,
    checked_space,
)
from dfm2.library.entry import DangerEntry
from dfm2.library.migrations import Migration, check_version, migrate
from dfm2.library.rows import COLUMNS, entry_to_row, row_to_entry
from dfm2.library.sqlite_schema import MIGRATIONS, SCHEMA_VERSION, SET_META_SQL, UPSERT_SQL
from dfm2.perception.base import FixedFeatureSpace


class SqliteLibraryStore(FixedFeatureSpace, LibraryStore):
    """A :class:`LibraryStore` in one SQLite file, bound to one feature space.

    Opening a new (or empty) file creates the schema for ``encoder_id`` /
    ``embedding_dim`` (and ``embodiment``, if given); opening an existing one checks
    them against what it stores, migrates an older schema and binds a file without an
    embodiment to the one given.

    Raises
    ------
    LibraryMismatchError: the file stores another encoder id, embedding dim or embodiment.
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
        embodiment: str | None = None,
        timeout_s: float = 5.0,
    ) -> None:
        encoder_id, dim = checked_space(encoder_id, embedding_dim)
        self._open(Path(path), encoder_id, dim, checked_embodiment(embodiment), timeout_s)

    @classmethod
    def open_existing(
        cls,
        path: str | PathLike[str],
        *,
        embodiment: str | None = None,
        timeout_s: float = 5.0,
        read_only: bool = False,
    ) -> SqliteLibraryStore:
        """Open an existing library, reading its encoder id and dimension from the file;
        ``embodiment``: check (or, writable, bind) the file's; ``read_only``: never write
        to it (no journal-mode switch, no migration; a write raises), for commands that
        only look."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"library database not found: {p}")
        store = cls.__new__(cls)
        store._open(p, None, None, checked_embodiment(embodiment), timeout_s, read_only=read_only)
        return store

    # -- opening -------------------------------------------------------------------------

    def _open(
        self,
        path: Path,
        encoder_id: str | None,
        dim: int | None,
        embodiment: str | None,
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
            if not read_only and self._needs_writing(meta, embodiment):
                meta = self._prepare(conn, encoder_id, dim, embodiment)
            if meta is None:
                raise LibraryCorruptError(f"path: {path} is not a danger library (no meta table)")
            self._encoder_id, self._dim, self._embodiment = self._check_meta(
                meta, encoder_id, dim, embodiment
            )
            self._store_id = meta.get("store_id") or f"file:{path.resolve()}"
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

    @staticmethod
    def _needs_writing(meta: dict[str, str] | None, embodiment: str | None) -> bool:
        """Whether opening must write: create the schema, migrate it or bind the embodiment."""
        if meta is None:
            return True
        if embodiment is not None and "embodiment" not in meta:
            return True
        return meta.get("schema_version", "").isdigit() and (
            int(meta["schema_version"]) < SCHEMA_VERSION
        )

    def _prepare(
        self,
        conn: sqlite3.Connection,
        encoder_id: str | None,
        dim: int | None,
        embodiment: str | None,
    ) -> dict[str, str]:
        """Create, migrate and bind in one ``BEGIN IMMEDIATE`` transaction (another
        process may be doing the same: everything is decided on what it holds then)."""
        conn.execute("BEGIN IMMEDIATE")
        try:
            meta = self._read_meta(conn)
            if meta is None:
                if encoder_id is None or dim is None:
                    raise LibraryCorruptError(
                        f"path: {self._path} is not a danger library (no meta table)"
                    )
                if conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]:
                    raise LibraryCorruptError(
                        f"path: {self._path} is an SQLite database of something else "
                        "(it has tables but no danger-library meta table)"
                    )
                current = 0
            else:
                self._check_meta(meta, encoder_id, dim, embodiment)  # refuse before writing
                current = int(meta["schema_version"])

            def record(step: Migration[sqlite3.Connection]) -> None:
                conn.execute(SET_META_SQL, ("schema_version", str(step.version)))

            migrate(MIGRATIONS, conn, current, f"path: {self._path}", record)
            if meta is None:
                conn.execute(SET_META_SQL, ("encoder_id", encoder_id))
                conn.execute(SET_META_SQL, ("embedding_dim", str(dim)))
            if embodiment is not None and (meta is None or "embodiment" not in meta):
                conn.execute(SET_META_SQL, ("embodiment", embodiment))
            meta = self._read_meta(conn)
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
        assert meta is not None
        return meta

    def _check_meta(
        self,
        meta: dict[str, str],
        encoder_id: str | None,
        dim: int | None,
        embodiment: str | None,
    ) -> tuple[str, int, str | None]:
        try:
            version = int(meta["schema_version"])
            stored_enc = meta["encoder_id"]
            stored_dim = int(meta["embedding_dim"])
        except (KeyError, ValueError) as exc:
            raise LibraryCorruptError(
                f"path: {self._path} has a damaged meta table ({exc})"
            ) from None
        check_version(MIGRATIONS, version, f"path: {self._path}")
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
        stored_body = meta.get("embodiment")
        check_embodiment(stored_body, embodiment, str(self._path))
        return stored_enc, stored_dim, stored_body if stored_body is not None else embodiment

    # -- LibraryStore ---------------------------------------------------------------------

    @property
    def path(self) -> Path:
        """The library file."""
        return self._path

    @property
    def location(self) -> str:
        return str(self._path)

    @property
    def embodiment(self) -> str | None:
        return self._embodiment

    @property
    def store_id(self) -> str:
        """The file's uuid (``meta.store_id``, schema v2)."""
        return self._store_id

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
            yield _SqliteTransaction(
                self, conn, self._select_all, others_committed=version != self._seen_version
            )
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
            f"embedding_dim={self._dim}, embodiment={self._embodiment!r})"
        )


class _SqliteTransaction(ConnectionTransaction, SyncLedger):
    """The handle :meth:`SqliteLibraryStore.transaction` yields (valid inside its block)."""

    def upsert(self, entries: Sequence[DangerEntry]) -> None:
        for entry in self._store.check_batch(entries):
            self._conn.execute(UPSERT_SQL, entry_to_row(entry))

    def delete(self, entry_id: str) -> bool:
        cur = self._conn.execute("DELETE FROM entries WHERE entry_id = ?", (entry_id,))
        return cur.rowcount > 0

    # -- SyncLedger (schema v2) -------------------------------------------------------------

    def sync_base(self, peer_id: str) -> dict[str, int]:
        rows = self._conn.execute(
            "SELECT entry_id, synced_count FROM sync_base WHERE peer_id = ?", (peer_id,)
        )
        return {r[0]: int(r[1]) for r in rows}

    def set_sync_base(self, peer_id: str, counts: Mapping[str, int]) -> None:
        self._conn.executemany(
            "INSERT INTO sync_base (peer_id, entry_id, synced_count) VALUES (?, ?, ?) "
            "ON CONFLICT(peer_id, entry_id) DO UPDATE SET synced_count = excluded.synced_count",
            [(peer_id, eid, int(n)) for eid, n in counts.items()],
        )

    def pending_sync(self, peer_id: str) -> PendingSync | None:
        row = self._conn.execute(
            "SELECT sync_id, counts_json FROM sync_pending WHERE peer_id = ?", (peer_id,)
        ).fetchone()
        return None if row is None else PendingSync(row[0], json.loads(row[1]))

    def set_pending_sync(self, peer_id: str, pending: PendingSync | None) -> None:
        self._conn.execute("DELETE FROM sync_pending WHERE peer_id = ?", (peer_id,))
        if pending is not None:
            self._conn.execute(
                "INSERT INTO sync_pending (peer_id, sync_id, counts_json) VALUES (?, ?, ?)",
                (peer_id, pending.sync_id, json.dumps(pending.counts)),
            )
