"""One write transaction on a fleet library namespace (:mod:`dfm2.library.pg_store`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import psycopg

from dfm2.library.base import ConnectionTransaction, SyncReceipts
from dfm2.library.entry import DangerEntry
from dfm2.library.pg_schema import UPSERT_SQL
from dfm2.library.rows import entry_to_row

if TYPE_CHECKING:
    from dfm2.library.pg_store import PostgresLibraryStore


class PgTransaction(ConnectionTransaction, SyncReceipts):
    """The handle :meth:`PostgresLibraryStore.transaction` yields (valid inside its
    block): its writes carry the namespace version the transaction will commit as, and
    :attr:`written` tells the store which rows it knows as written once it commits."""

    def __init__(
        self,
        store: PostgresLibraryStore,
        conn: psycopg.Connection[Any],
        version: int,
        *,
        others_committed: bool,
    ) -> None:
        super().__init__(store, conn, store._select_all, others_committed=others_committed)
        self._library_id = store.library_id
        self._version = version  # what the namespace's version becomes if this writes
        self.written: dict[str, DangerEntry | None] = {}  # entry id -> as written (None: deleted)

    def upsert(self, entries: Sequence[DangerEntry]) -> None:
        batch = self._store.check_batch(entries)
        if batch:
            lib, version = self._library_id, self._version
            with self._conn.cursor() as cur:
                cur.executemany(UPSERT_SQL, [(lib, version, *entry_to_row(e)) for e in batch])
            self.written.update((e.entry_id, e) for e in batch)

    @property
    def wrote(self) -> bool:
        """Whether this transaction changed any row."""
        return bool(self.written)

    def delete(self, entry_id: str) -> bool:
        cur = self._conn.execute(
            "DELETE FROM dfm2_entries WHERE library_id = %s AND entry_id = %s",
            (self._library_id, entry_id),
        )
        if cur.rowcount > 0:
            self.written[entry_id] = None
        return cur.rowcount > 0

    # -- SyncReceipts -------------------------------------------------------------------

    def has_receipt(self, sync_id: str) -> bool:
        row = self._conn.execute(
            "SELECT 1 FROM dfm2_sync_receipts WHERE sync_id = %s", (sync_id,)
        ).fetchone()
        return row is not None

    def add_receipt(self, sync_id: str, peer_id: str) -> None:
        self._conn.execute(
            "INSERT INTO dfm2_sync_receipts (sync_id, library_id, peer_id) VALUES (%s, %s, %s)",
            (sync_id, self._library_id, peer_id),
        )
