"""Interface of a persistent danger-library store, and the errors stores raise.

A store holds the entries of one library, all in one encoder's feature space
(``encoder_id``) with one embedding length (``embedding_dim``). Mixing feature
spaces would make cosine similarities meaningless, so stores refuse it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from contextlib import AbstractContextManager
from types import TracebackType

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


class LibraryStore(FeatureSpace):
    """Persistent storage of :class:`DangerEntry` objects, all in the feature space
    ``encoder_id`` with embeddings of length ``embedding_dim``.

    Implementations must make a :meth:`transaction` (and so :meth:`upsert` of a whole
    batch) atomic: after a crash either all of its writes are stored or none is; and
    several writers (threads, processes) on one store must be serialised so that a
    read-modify-write inside one transaction never loses another writer's update.
    """

    @abstractmethod
    def load_all(self) -> list[DangerEntry]:
        """Every stored entry, in first-insertion order."""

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
