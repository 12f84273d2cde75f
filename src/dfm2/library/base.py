"""Interface of a persistent danger-library store, and the errors stores raise.

A store holds the entries of one library, all in one encoder's feature space
(``encoder_id``) with one embedding length (``embedding_dim``). Mixing feature
spaces would make cosine similarities meaningless, so stores refuse it.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from types import TracebackType
from typing import Any

import numpy as np

from dfm2.library.entry import DangerEntry
from dfm2.perception.base import FeatureSpace


class LibraryMismatchError(ValueError):
    """A library or entry is in another feature space (encoder id or embedding dim)."""


class LibraryCorruptError(ValueError):
    """A library file is not a readable danger library (not SQLite, damaged, or foreign)."""


class LibrarySchemaError(ValueError):
    """A library file was written with a schema version this code does not know."""


class LibraryTransaction(ABC):
    """One atomic read-modify-write on a :class:`LibraryStore` (see
    :meth:`LibraryStore.transaction`).

    While it is open no other writer can commit, so what :meth:`load_all` returns is
    the current state and stays current until the writes made here commit together.
    """

    @property
    @abstractmethod
    def others_committed(self) -> bool:
        """Whether another connection (another process, or another store object on the
        same file) committed changes since this store last read or wrote: a cache built
        from the store's earlier reads is stale and must be re-read with :meth:`load_all`."""

    @abstractmethod
    def load_all(self) -> list[DangerEntry]:
        """Every stored entry, in first-insertion order, as of now."""

    @abstractmethod
    def upsert(self, entries: Sequence[DangerEntry]) -> None:
        """Insert or replace (by ``entry_id``) entries; commits with the transaction."""

    @abstractmethod
    def delete(self, entry_id: str) -> bool:
        """Remove one entry (commits with the transaction); returns whether it existed."""


class ConnectionTransaction(LibraryTransaction):
    """What the SQL stores' transaction handles share: the ``store``, its connection
    ``conn`` inside the open transaction, ``read_all(conn)`` reading every entry through
    it, and whether others committed before it began."""

    def __init__(
        self,
        store: LibraryStore,
        conn: Any,
        read_all: Callable[[Any], list[DangerEntry]],
        *,
        others_committed: bool,
    ) -> None:
        self._store = store
        self._conn = conn
        self._read_all = read_all
        self._others_committed = others_committed

    @property
    def others_committed(self) -> bool:
        return self._others_committed

    def load_all(self) -> list[DangerEntry]:
        return self._read_all(self._conn)


@dataclass(frozen=True)
class PendingSync:
    """A sync a robot's store started with a fleet store and has not seen finish:
    ``sync_id`` (the fleet keeps a receipt under it once its side committed) and the
    local encounter counts it sent, by entry id."""

    sync_id: str
    counts: dict[str, int]


class SyncLedger(ABC):
    """What a robot's store keeps of its syncs with fleet stores (``peer_id`` = the
    fleet store's :attr:`LibraryStore.store_id`), see :mod:`dfm2.library.sync`."""

    @abstractmethod
    def sync_base(self, peer_id: str) -> dict[str, int]:
        """Per entry id: the encounter count the peer already holds of this store's."""

    @abstractmethod
    def set_sync_base(self, peer_id: str, counts: Mapping[str, int]) -> None:
        """Set (insert or replace) the base count of the given entries."""

    @abstractmethod
    def pending_sync(self, peer_id: str) -> PendingSync | None:
        """The sync with the peer that started and did not finish, if any."""

    @abstractmethod
    def set_pending_sync(self, peer_id: str, pending: PendingSync | None) -> None:
        """Record (or with ``None`` clear) the unfinished sync with the peer."""


class SyncReceipts(ABC):
    """What a fleet store keeps of the syncs it took in: one receipt per sync id."""

    @abstractmethod
    def has_receipt(self, sync_id: str) -> bool:
        """Whether the sync ``sync_id`` committed here."""

    @abstractmethod
    def add_receipt(self, sync_id: str, peer_id: str) -> None:
        """Keep a receipt of ``sync_id`` from store ``peer_id`` (commits with the transaction)."""


class Subscription(ABC):
    """A running watch on a store's changes (:meth:`LibraryStore.subscribe`)."""

    @abstractmethod
    def wait_ready(self, timeout_s: float) -> bool:
        """Block until changes committed from now on are sure to be announced (or
        ``timeout_s`` passed); whether they are."""

    @abstractmethod
    def close(self) -> None:
        """Stop watching (waits for the watcher to stop); calling it twice is harmless."""


class LibraryStore(FeatureSpace):
    """Persistent storage of :class:`DangerEntry` objects, all in the feature space
    ``encoder_id`` with embeddings of length ``embedding_dim``, for one embodiment
    (``embodiment``: the kind of robot whose experience they are, e.g. ``"quadrotor"``;
    a drone's entries are never a wheeled robot's).

    Implementations must make a :meth:`transaction` (and so :meth:`upsert` of a whole
    batch) atomic: after a crash either all of its writes are stored or none is; and
    several writers (threads, processes) on one store must be serialised so that a
    read-modify-write inside one transaction never loses another writer's update.
    """

    #: whether :meth:`subscribe` works (the store announces other writers' commits)
    announces_changes: bool = False

    @property
    @abstractmethod
    def embodiment(self) -> str | None:
        """The embodiment namespace of the entries; ``None``: not bound to one yet."""

    @property
    @abstractmethod
    def store_id(self) -> str:
        """A stable id of this store (the library it holds), the same from every process."""

    @property
    @abstractmethod
    def location(self) -> str:
        """Where the store is, for messages: a file path or a URL without its password."""

    @abstractmethod
    def load_all(self) -> list[DangerEntry]:
        """Every stored entry, in first-insertion order."""

    def subscribe(self, on_change: Callable[[], None]) -> Subscription:
        """Call ``on_change()`` (from a background thread) soon after another writer
        commits a change; stores that cannot announce changes refuse with
        ``ValueError`` (see :attr:`announces_changes`)."""
        raise ValueError(
            f"store: {self.location} does not announce other writers' changes; "
            "call DangerLibrary.refresh() to take them in"
        )

    @abstractmethod
    def transaction(self) -> AbstractContextManager[LibraryTransaction]:
        """An exclusive write transaction: ``with store.transaction() as tx: ...``
        commits the writes made through ``tx`` when the block ends, and rolls all of
        them back if it raises."""

    def upsert(self, entries: Sequence[DangerEntry]) -> None:
        """Insert or replace (by ``entry_id``) a batch of entries, atomically."""
        with self.transaction() as tx:
            tx.upsert(entries)

    def delete(self, entry_id: str) -> bool:
        """Remove one entry; returns whether it existed."""
        with self.transaction() as tx:
            return tx.delete(entry_id)

    @abstractmethod
    def close(self) -> None:
        """Release the store's resources; calling it twice is harmless."""

    def check_entry(self, entry: DangerEntry, name: str = "entry") -> None:
        """Raise :class:`LibraryMismatchError` if ``entry`` is in another feature space."""
        check_feature_space(entry, self.encoder_id, self.embedding_dim, name)

    def check_batch(self, entries: Sequence[DangerEntry]) -> list[DangerEntry]:
        """``entries`` as a list, after checking every one fits (``entries[i]`` named)."""
        if isinstance(entries, DangerEntry) or not isinstance(entries, Sequence):
            raise ValueError("entries: expected a sequence of DangerEntry")
        for i, entry in enumerate(entries):
            self.check_entry(entry, f"entries[{i}]")
        return list(entries)

    def __enter__(self) -> LibraryStore:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def check_feature_space(
    entry: DangerEntry, encoder_id: str, embedding_dim: int, name: str = "entry"
) -> None:
    """Raise :class:`LibraryMismatchError` naming ``name`` if ``entry`` does not fit."""
    if not isinstance(entry, DangerEntry):
        raise ValueError(f"{name}: expected a DangerEntry, got {type(entry).__name__}")
    if entry.encoder_id != encoder_id:
        raise LibraryMismatchError(
            f"{name}.encoder_id: entry is in feature space {entry.encoder_id!r} "
            f"but the library uses {encoder_id!r}"
        )
    if entry.embedding_dim != embedding_dim:
        raise LibraryMismatchError(
            f"{name}.embedding: entry has dimension {entry.embedding_dim} "
            f"but the library uses embedding_dim={embedding_dim}"
        )


def checked_space(encoder_id: object, embedding_dim: object) -> tuple[str, int]:
    """``(encoder_id, int(embedding_dim))`` after checking that the id is a non-empty
    string and the dimension an int >= 1 (a library's or a store's constructor)."""
    if not isinstance(encoder_id, str) or not encoder_id.strip():
        raise ValueError(f"encoder_id: must be a non-empty string, got {encoder_id!r}")
    if isinstance(embedding_dim, bool) or not isinstance(embedding_dim, int | np.integer):
        raise ValueError(f"embedding_dim: must be an int, got {embedding_dim!r}")
    if embedding_dim < 1:
        raise ValueError(f"embedding_dim: must be >= 1, got {embedding_dim}")
    return encoder_id, int(embedding_dim)


def checked_embodiment(embodiment: object) -> str | None:
    """``embodiment`` after checking it is ``None`` or a non-empty string without
    surrounding spaces (a namespace name, e.g. ``"quadrotor"``, ``"wheeled robot"``)."""
    if embodiment is None:
        return None
    if not isinstance(embodiment, str) or not embodiment.strip():
        raise ValueError(f"embodiment: must be a non-empty string, got {embodiment!r}")
    if embodiment != embodiment.strip():
        raise ValueError(f"embodiment: {embodiment!r} has surrounding spaces")
    return embodiment


def check_embodiment(stored: str | None, requested: str | None, where: str) -> None:
    """Raise :class:`LibraryMismatchError` if a store bound to ``stored`` is asked for
    another embodiment ``requested`` (``None`` on either side: nothing to compare)."""
    if stored is not None and requested is not None and stored != requested:
        raise LibraryMismatchError(
            f"embodiment: library {where} holds the experience of embodiment={stored!r} "
            f"but embodiment={requested!r} was requested (one kind of robot never "
            "matches another's entries)"
        )


def redacted_url(url: str) -> str:
    """``url`` with any password (``user:PASSWORD@``, ``password=…``) shown as ``***``,
    for messages and saved configs."""
    url = re.sub(r"(://[^/@:?#]*:)[^/@?#]*@", r"\1***@", url)
    return re.sub(r"(password=)[^&\s]*", r"\1***", url)
