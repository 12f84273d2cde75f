"""A fleet's danger library on a PostgreSQL server (psycopg 3).

``PostgresLibraryStore(url, encoder_id, embedding_dim, embodiment=...)`` opens the
namespace (embodiment, encoder_id) of the fleet database at ``url``, creating the
schema (:mod:`dfm2.library.pg_schema`) or migrating an older one, and the namespace,
on first use. Entries of other namespaces are invisible to it: a drone's entries are
never loaded, so never matched, by a wheeled robot.

Several writers (robots, processes, threads): every :meth:`transaction` is one server
transaction that first locks its namespace's row in ``dfm2_libraries`` with
``SELECT … FOR UPDATE`` — the PostgreSQL counterpart of SQLite's ``BEGIN IMMEDIATE``.
Writers of one namespace queue there (up to ``timeout_s``, then ``ValueError`` naming
the URL and namespace), so what a transaction reads after the lock is what every
earlier writer committed (READ COMMITTED re-reads per statement), and its
read-modify-write cannot lose another's update. The row's ``version`` is bumped by
each committed write: :attr:`LibraryTransaction.others_committed` compares it with
the version this store last saw, and ``pg_notify`` announces it to the listeners
(:mod:`dfm2.library.pg_listen`) at commit.

A broken connection (server restart, network) is replaced at the next call; the call
that met it fails with ``ValueError`` naming the URL (never its password) and nothing
of its transaction is committed.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import psycopg
from psycopg import errors as pg_errors
from psycopg.rows import tuple_row

from dfm2.library.base import (
    LibraryCorruptError,
    LibraryMismatchError,
    LibraryStore,
    LibraryTransaction,
    Subscription,
    checked_embodiment,
    checked_space,
    redacted_url,
)
from dfm2.library.entry import DangerEntry
from dfm2.library.migrations import Migration, check_version, migrate
from dfm2.library.pg_connect import connect, list_namespaces
from dfm2.library.pg_schema import (
    CREATE_VERSION_TABLE_SQL,
    MIGRATION_LOCK_KEY,
    MIGRATIONS,
    NOTIFY_CHANNEL,
    SELECT_ALL_V1_SQL,
    SELECT_ENTRIES_SQL,
    SELECT_VERSIONS_SQL,
)
from dfm2.library.pg_transaction import PgTransaction
from dfm2.library.rows import row_to_entry
from dfm2.perception.base import FixedFeatureSpace

URL_SCHEMES = ("postgresql", "postgres")


class PostgresLibraryStore(FixedFeatureSpace, LibraryStore):
    """A :class:`LibraryStore` in one namespace (embodiment, encoder_id) of a fleet
    database on a PostgreSQL server (module docstring).

    Parameters
    ----------
    url: ``postgresql://[user[:password]@][host][:port]/dbname[?param=value…]`` (or
        ``postgres://``); libpq's parameters, e.g. ``?host=/run/postgresql`` for a
        Unix socket. The database must exist; the tables are created on first use.
    encoder_id, embedding_dim: the feature space; a namespace that exists with
        another dimension is refused.
    embodiment: the kind of robot, e.g. ``"quadrotor"``; required.
    timeout_s: how long to wait to connect and for another writer's lock.
    read_only: never write (no schema creation or migration; writes raise).

    Raises ``ValueError`` naming the URL (unreachable server, bad URL),
    :class:`LibraryMismatchError` (dimension), :class:`LibrarySchemaError` (a newer
    schema), :class:`LibraryCorruptError` (a damaged row or schema).
    """

    announces_changes = True

    def __init__(
        self,
        url: str,
        encoder_id: str,
        embedding_dim: int,
        *,
        embodiment: str,
        timeout_s: float = 5.0,
        read_only: bool = False,
    ) -> None:
        encoder_id, dim = checked_space(encoder_id, embedding_dim)
        body = checked_embodiment(embodiment)
        if body is None:
            raise ValueError(
                "embodiment: a fleet library is shared by robots of one kind; name it "
                "(e.g. 'quadrotor', 'wheeled robot')"
            )
        if not isinstance(url, str) or url.split("://", 1)[0] not in URL_SCHEMES:
            raise ValueError(f"url: expected postgresql://…, got {url!r}")
        if not (isinstance(timeout_s, int | float) and 0 < timeout_s < math.inf):
            raise ValueError(f"timeout_s: must be a positive number of seconds, got {timeout_s!r}")
        self._url, self._shown = url, redacted_url(url)
        self._encoder_id, self._dim, self._embodiment = encoder_id, dim, body
        self._timeout_s, self._read_only = float(timeout_s), read_only
        self._lock = threading.RLock()
        self._closed = False
        self._subscriptions: list[Subscription] = []
        self._seen_version: int | None = None
        # entry id -> (written_version, decoded entry) of the rows last read or written
        self._decoded: dict[str, tuple[int, DangerEntry]] = {}
        self._conn: psycopg.Connection[Any] | None = None
        try:
            with self._errors("open"):
                conn = self._live_conn()
                with conn.transaction():
                    self.schema_version = self._prepare_schema(conn)
                    self._fleet_id, self._library_id = self._prepare_namespace(conn)
        except BaseException:
            self.close()
            raise

    @classmethod
    def open_existing(
        cls,
        url: str,
        *,
        embodiment: str | None = None,
        encoder_id: str | None = None,
        timeout_s: float = 5.0,
        read_only: bool = False,
    ) -> PostgresLibraryStore:
        """Open the one existing namespace that fits ``embodiment`` / ``encoder_id``
        (either may be left out when only one library fits); ``ValueError`` listing
        the namespaces when none or several do."""
        spaces = list_namespaces(url, timeout_s=timeout_s)
        fits = [
            s
            for s in spaces
            if embodiment in (None, s.embodiment) and encoder_id in (None, s.encoder_id)
        ]
        if len(fits) != 1:
            known = ", ".join(f"{s.embodiment!r} / {s.encoder_id!r}" for s in spaces) or "none"
            wanted = f"embodiment={embodiment!r}, encoder_id={encoder_id!r}"
            what = "no library fits" if not fits else f"{len(fits)} libraries fit"
            raise ValueError(
                f"url: {redacted_url(url)}: {what} {wanted} (its libraries, embodiment / "
                f"encoder id: {known}); name one with --embodiment and --encoder-id"
            )
        (space,) = fits
        return cls(
            url,
            space.encoder_id,
            space.embedding_dim,
            embodiment=space.embodiment,
            timeout_s=timeout_s,
            read_only=read_only,
        )

    # -- opening ----------------------------------------------------------------------------

    def _prepare_schema(self, conn: psycopg.Connection[Any]) -> int:
        """Create or migrate the schema (serialised by an advisory lock); its version."""
        if not self._read_only:
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (MIGRATION_LOCK_KEY,))
            conn.execute(CREATE_VERSION_TABLE_SQL)
        elif conn.execute("SELECT to_regclass('dfm2_schema') AS t").fetchone()["t"] is None:
            raise ValueError(f"url: {self._shown} holds no dfm2 library (no dfm2_schema table)")
        row = conn.execute("SELECT coalesce(max(version), 0) AS v FROM dfm2_schema").fetchone()
        current = int(row["v"])
        if self._read_only:
            check_version(MIGRATIONS, current, f"url: {self._shown}")
            return current

        def record(step: Migration[Any]) -> None:
            conn.execute(
                "INSERT INTO dfm2_schema (version, description) VALUES (%s, %s)",
                (step.version, step.description),
            )

        migrate(MIGRATIONS, conn, current, f"url: {self._shown}", record)
        return len(MIGRATIONS)

    def _prepare_namespace(self, conn: psycopg.Connection[Any]) -> tuple[str, int]:
        fleet = conn.execute("SELECT value FROM dfm2_meta WHERE key = 'fleet_id'").fetchone()
        if fleet is None:
            raise LibraryCorruptError(f"url: {self._shown}: dfm2_meta has no fleet_id")
        space = (self._embodiment, self._encoder_id)
        if not self._read_only:
            conn.execute(
                "INSERT INTO dfm2_libraries (embodiment, encoder_id, embedding_dim) "
                "VALUES (%s, %s, %s) ON CONFLICT (embodiment, encoder_id) DO NOTHING",
                (*space, self._dim),
            )
        row = conn.execute(
            "SELECT library_id, embedding_dim FROM dfm2_libraries "
            "WHERE embodiment = %s AND encoder_id = %s",
            space,
        ).fetchone()
        if row is None:
            raise ValueError(f"url: {self._shown} holds no library {self.namespace_label}")
        if row["embedding_dim"] != self._dim:
            raise LibraryMismatchError(
                f"embedding_dim: library {self.location} stores embedding_dim="
                f"{row['embedding_dim']} but embedding_dim={self._dim} was requested"
            )
        return str(fleet["value"]), int(row["library_id"])

    # -- connection and errors ------------------------------------------------------------

    def _live_conn(self) -> psycopg.Connection[Any]:
        if self._closed:
            raise ValueError(f"store: the library store at {self.location} is closed")
        if self._conn is None or self._conn.closed or self._conn.broken:
            if self._conn is not None:
                self._conn.close()
            self._conn = connect(self._url, self._timeout_s)
            self._conn.read_only = self._read_only
        return self._conn

    @contextmanager
    def _errors(self, what: str) -> Iterator[None]:
        """Map psycopg's errors to ``ValueError`` / :class:`LibraryCorruptError` naming
        the URL and namespace."""
        try:
            yield
        except pg_errors.LockNotAvailable:
            raise ValueError(
                f"url: cannot write library {self.location}: another writer held it for "
                f"more than timeout_s={self._timeout_s:g} s"
            ) from None
        except (pg_errors.UndefinedTable, pg_errors.UndefinedColumn) as exc:
            raise LibraryCorruptError(
                f"url: {self.location} is not a readable dfm2 library ({exc})"
            ) from None
        except psycopg.Error as exc:
            detail = str(exc).strip().replace("\n", " ")
            raise ValueError(f"url: cannot {what} library {self.location} ({detail})") from None

    # -- LibraryStore ---------------------------------------------------------------------

    @property
    def url(self) -> str:
        """The server URL, password left out."""
        return self._shown

    @property
    def namespace_label(self) -> str:
        """``embodiment / encoder_id``, for messages."""
        return f"{self._embodiment!r} / {self._encoder_id!r}"

    @property
    def location(self) -> str:
        return f"{self._shown} [{self.namespace_label}]"

    @property
    def embodiment(self) -> str:
        return self._embodiment

    @property
    def store_id(self) -> str:
        """``<fleet uuid>/<library id>``: the same from every robot."""
        return f"{self._fleet_id}/{self._library_id}"

    @property
    def library_id(self) -> int:
        """The namespace's row id in ``dfm2_libraries``."""
        return self._library_id

    @property
    def seen_version(self) -> int | None:
        """The namespace's version as of this store's last read or write."""
        return self._seen_version

    def _select_all(self, conn: psycopg.Connection[Any]) -> list[DangerEntry]:
        """Every entry in insertion order; only rows written since this store last read
        or wrote them are fetched and decoded (``written_version``), the others are the
        entry objects decoded before (a read-only store on a v1 database decodes all)."""
        if self.schema_version < 2:
            stale = conn.execute(SELECT_ALL_V1_SQL, (self._library_id,)).fetchall()
            listed, known = [(r["entry_id"], r["written_version"]) for r in stale], {}
        else:
            with conn.cursor(row_factory=tuple_row) as cur:  # K small rows: tuples are cheaper
                listed = cur.execute(SELECT_VERSIONS_SQL, (self._library_id,)).fetchall()
            known = self._decoded
            ids = [eid for eid, v in listed if known.get(eid, (-1,))[0] != v]
            stale = (
                conn.execute(SELECT_ENTRIES_SQL, (self._library_id, ids)).fetchall() if ids else []
            )
        fresh: dict[str, tuple[int, DangerEntry]] = {}
        for row in stale:
            try:
                fresh[row["entry_id"]] = (row["written_version"], row_to_entry(row, self._dim))
            except ValueError as exc:
                raise LibraryCorruptError(
                    f"url: {self.location}: entry {row['entry_id']!r} is damaged ({exc})"
                ) from None
        self._decoded = {eid: fresh.get(eid) or known[eid] for eid, _ in listed}
        return [entry for _, entry in self._decoded.values()]

    def _version(self, conn: psycopg.Connection[Any], lock: str = "") -> int:
        row = conn.execute(
            f"SELECT version FROM dfm2_libraries WHERE library_id = %s {lock}",
            (self._library_id,),
        ).fetchone()
        if row is None:
            raise LibraryCorruptError(f"url: {self.location}: the library was deleted")
        return int(row["version"])

    def load_all(self) -> list[DangerEntry]:
        with self._lock, self._errors("read"):
            conn = self._live_conn()
            with conn.transaction():  # one snapshot: rows and version
                conn.execute("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ")
                version = self._version(conn)
                entries = self._select_all(conn)
            self._seen_version = version
        return entries

    @contextmanager
    def transaction(self) -> Iterator[LibraryTransaction]:
        """One server transaction holding the namespace's row lock (module docstring):
        commits the writes made through the handle when the block ends, rolls them all
        back if it raises; a read-only store refuses with ``ValueError``."""
        with self._lock, self._errors("write"):
            conn = self._live_conn()
            with conn.transaction():
                wait_ms = f"{math.ceil(1000 * self._timeout_s)}ms"
                conn.execute("SELECT set_config('lock_timeout', %s, true)", (wait_ms,))
                version = self._version(conn, "FOR UPDATE")
                tx = PgTransaction(
                    self, conn, version + 1, others_committed=version != self._seen_version
                )
                yield tx
                if tx.wrote:
                    version += 1
                    conn.execute(
                        "UPDATE dfm2_libraries SET version = %s WHERE library_id = %s",
                        (version, self._library_id),
                    )
                    conn.execute(
                        "SELECT pg_notify(%s, %s)",
                        (NOTIFY_CHANNEL, f"{self._library_id} {version}"),
                    )
            self._seen_version = version
            for entry_id, entry in tx.written.items():  # committed: as the rows now are
                if entry is None:
                    self._decoded.pop(entry_id, None)
                else:
                    self._decoded[entry_id] = (version, entry)

    def subscribe(self, on_change: Callable[[], None]) -> Subscription:
        """Call ``on_change()`` from a listener thread within milliseconds of another
        writer's commit to this namespace (``LISTEN``/``NOTIFY``; see
        :class:`dfm2.library.pg_listen.ChangeListener`)."""
        from dfm2.library.pg_listen import ChangeListener

        with self._lock:
            self._live_conn()  # refuse on a closed store
            listener = ChangeListener(
                self._url, self._library_id, lambda: self._seen_version, on_change
            )
            self._subscriptions.append(listener)
        return listener

    def close(self) -> None:
        with self._lock:
            subscriptions, self._subscriptions = self._subscriptions, []
            self._closed = True
            if self._conn is not None:
                self._conn.close()
                self._conn = None
        for sub in subscriptions:
            sub.close()

    def __enter__(self) -> PostgresLibraryStore:
        return self

    def __repr__(self) -> str:
        return (
            f"PostgresLibraryStore({self._shown!r}, encoder_id={self._encoder_id!r}, "
            f"embedding_dim={self._dim}, embodiment={self._embodiment!r})"
        )
