"""``sync``: a robot's own library and its fleet's, merged both ways.

A robot keeps its experience in its own store (a SQLite file: it flies offline) and
shares it through the fleet store (PostgreSQL). :func:`sync_stores` leaves both
holding the union of their entries (by ``entry_id``), each entry both held and either
changed merged by :func:`dfm2.library.merging.merge_entries`: the richer field with
its voxels, the newer description, and the encounters both sides counted since they
last agreed added up. It is idempotent: a second sync changes no entry.

To add up encounters exactly, the robot's store keeps a ledger per fleet store
(:class:`~dfm2.library.base.SyncLedger`): the count the fleet already holds of each
entry. A sync runs in three transactions:

1. robot: settle an unfinished earlier sync (below), note what this one sends — its
   entries' counts, under a fresh ``sync_id`` — as pending;
2. fleet (holding its namespace lock): merge the robot's entries in, keep a receipt
   of ``sync_id`` (:class:`~dfm2.library.base.SyncReceipts`) if anything changed;
3. robot: merge the fleet's entries in — any encounter the robot's agent recorded
   meanwhile still counts — set the ledger to the fleet's counts, clear the pending.

If the process dies between 2 and 3, the next sync finds the pending sync and the
fleet's receipt of it, so the encounters it carried are not counted twice; without
a receipt the fleet never took them, and they are sent again.

Removal does not travel: an entry removed from one side comes back from the other at
the next sync (remove it on both).
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass

from dfm2.library.base import (
    LibraryMismatchError,
    LibraryStore,
    LibraryTransaction,
    PendingSync,
    SyncLedger,
    SyncReceipts,
)
from dfm2.library.entry import DangerEntry
from dfm2.library.merging import merge_entries


@dataclass(frozen=True)
class SyncReport:
    """What a sync wrote: entries new to the fleet (``pushed``) or to the robot
    (``pulled``), and entries both held that took a merged change (``updated_fleet``,
    ``updated_local``); ``entries``: how many both hold now."""

    pushed: int
    pulled: int
    updated_fleet: int
    updated_local: int
    entries: int

    @property
    def changed(self) -> bool:
        """Whether the sync wrote any entry on either side."""
        return bool(self.pushed or self.pulled or self.updated_fleet or self.updated_local)


def _ledger(tx: LibraryTransaction, store: LibraryStore) -> SyncLedger:
    if not isinstance(tx, SyncLedger):
        raise ValueError(
            f"db: {store.location} cannot keep a sync ledger (a robot's SQLite file can)"
        )
    return tx


def _receipts(tx: LibraryTransaction, store: LibraryStore) -> SyncReceipts:
    if not isinstance(tx, SyncReceipts):
        raise ValueError(f"fleet: {store.location} cannot keep sync receipts (a fleet store can)")
    return tx


def check_pair(local: LibraryStore, fleet: LibraryStore) -> None:
    """Refuse two stores of different feature spaces or embodiments, naming both."""
    mine = (local.embodiment, local.encoder_id, local.embedding_dim)
    theirs = (fleet.embodiment, fleet.encoder_id, fleet.embedding_dim)
    if mine != theirs:
        raise LibraryMismatchError(
            f"fleet: {fleet.location} holds (embodiment, encoder_id, embedding_dim)={theirs} "
            f"but {local.location} holds {mine}"
        )


def _merged_changes(
    incoming: list[DangerEntry],
    held: dict[str, DangerEntry],
    base: dict[str, int],
    *,
    into_fleet: bool,
) -> tuple[list[DangerEntry], int]:
    """The writes that merge ``incoming`` into the ``held`` entries of one side (the
    fleet's if ``into_fleet``, else the robot's), and how many of them are new there."""
    writes, new = [], 0
    for entry in incoming:
        have = held.get(entry.entry_id)
        if have is None:
            writes.append(entry)
            new += 1
            continue
        local, fleet = (entry, have) if into_fleet else (have, entry)
        merged = merge_entries(local, fleet, base.get(entry.entry_id))
        if merged != have:
            writes.append(merged)
    return writes, new


def sync_stores(local: LibraryStore, fleet: LibraryStore) -> SyncReport:
    """Merge ``local`` (a robot's store, keeping the ledger) and ``fleet`` both ways
    (module docstring); returns what was written."""
    check_pair(local, fleet)
    peer = fleet.store_id
    with local.transaction() as tx:  # 1
        ledger = _ledger(tx, local)
        base = ledger.sync_base(peer)
        unfinished = ledger.pending_sync(peer)
        if unfinished is not None:
            with fleet.transaction() as ftx:
                if _receipts(ftx, fleet).has_receipt(unfinished.sync_id):
                    base.update(unfinished.counts)
                    ledger.set_sync_base(peer, unfinished.counts)
        sent = tx.load_all()
        pending = PendingSync(uuid.uuid4().hex, {e.entry_id: e.encounter_count for e in sent})
        ledger.set_pending_sync(peer, pending)
    with fleet.transaction() as ftx:  # 2
        receipts = _receipts(ftx, fleet)
        held = {e.entry_id: e for e in ftx.load_all()}
        to_fleet, pushed = _merged_changes(sent, held, base, into_fleet=True)
        if to_fleet:
            ftx.upsert(to_fleet)
            receipts.add_receipt(pending.sync_id, local.store_id)
        after = ftx.load_all() if to_fleet else list(held.values())
    with local.transaction() as tx:  # 3
        ledger = _ledger(tx, local)
        now = {e.entry_id: e for e in tx.load_all()}
        # what the fleet holds already includes the counts this sync sent
        to_local, pulled = _merged_changes(after, now, base | pending.counts, into_fleet=False)
        tx.upsert(to_local)
        ledger.set_sync_base(peer, {e.entry_id: e.encounter_count for e in after})
        ledger.set_pending_sync(peer, None)
    return SyncReport(
        pushed=pushed,
        pulled=pulled,
        updated_fleet=len(to_fleet) - pushed,
        updated_local=len(to_local) - pulled,
        entries=len({e.entry_id for e in after} | set(now)),
    )
