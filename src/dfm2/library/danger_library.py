"""The danger library Ω_t: remembered adversities, matched by cosine similarity (§IV-A).

The library keeps its entries in memory, stacked as a (K, D) float32 matrix of
unit embeddings so that matching Q queries is one (Q, D)·(D, K) product, and
writes every change through to an optional persistent :class:`LibraryStore`
*before* changing memory (if the store refuses, the library is unchanged).

Several processes may share one store: each write is decided and written inside one
exclusive store transaction, on the store's current rows (the cache re-reads first if
another writer committed), so no writer's update is lost. Between writes, reads see
this process's cache; :meth:`DangerLibrary.refresh` takes in the others' writes.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2.disturbance.base import FieldParams
from dfm2.library.base import (
    LibraryMismatchError,
    LibraryStore,
    LibraryTransaction,
    check_feature_space,
    checked_space,
)
from dfm2.library.entry import DangerEntry
from dfm2.library.matching import cosine_top_k, unit_queries
from dfm2.perception.base import FixedFeatureSpace

# what DangerLibrary.modify may change (the id is the row; updated_at_s is the clock's)
_CHANGEABLE = frozenset(f.name for f in dataclasses.fields(DangerEntry)) - {
    "entry_id",
    "updated_at_s",
}


@dataclass(frozen=True)
class Match:
    """One library hit: the entry and its cosine similarity to the query, in [-1, 1]."""

    entry: DangerEntry
    similarity: float


class DangerLibrary(FixedFeatureSpace):
    """In-memory danger library Ω_t in one feature space, optionally persisted.

    Parameters
    ----------
    encoder_id: the feature space of every embedding, e.g. ``"sim-labels/minilm-l6"``.
    embedding_dim: D, the embedding length.
    store: persistent store to load from and write through to; ``None`` keeps the
        library in memory only. Its encoder id and dim must equal the library's.
    clock: wall-clock source [unix s] used for ``updated_at_s``; inject for tests.

    Snapshots returned by :meth:`embeddings` and :attr:`entry_ids` never change
    afterwards (mutations copy rather than overwrite rows), so a perception thread
    may hold them while the slow loop adds entries.
    """

    def __init__(
        self,
        encoder_id: str,
        embedding_dim: int,
        store: LibraryStore | None = None,
        *,
        clock: Callable[[], float] = time.time,
    ) -> None:
        encoder_id, dim = checked_space(encoder_id, embedding_dim)
        if not callable(clock):
            raise ValueError(f"clock: must be callable, got {clock!r}")
        self._encoder_id = encoder_id
        self._dim = dim
        self._store = store
        self._clock = clock
        self._lock = threading.RLock()
        self._entries: dict[str, DangerEntry] = {}
        self._ids: list[str] = []
        self._row: dict[str, int] = {}
        self._buf = np.empty((0, self._dim), dtype=np.float32)
        if store is not None:
            if store.encoder_id != encoder_id or store.embedding_dim != self._dim:
                raise LibraryMismatchError(
                    f"store: holds encoder_id={store.encoder_id!r}, embedding_dim="
                    f"{store.embedding_dim} but the library was asked for encoder_id="
                    f"{encoder_id!r}, embedding_dim={self._dim}"
                )
            self._load(store.load_all())

    # -- properties and container protocol ------------------------------------------------

    @property
    def store(self) -> LibraryStore | None:
        """The persistent store written through to, if any."""
        return self._store

    @property
    def entry_ids(self) -> tuple[str, ...]:
        """Entry ids in the row order of :meth:`embeddings`."""
        with self._lock:
            return tuple(self._ids)

    def embeddings(self) -> NDArray[np.float32]:
        """(K, D) read-only float32 unit embeddings, rows in :attr:`entry_ids` order."""
        with self._lock:
            view = self._buf[: len(self._ids)]
            view.flags.writeable = False
            return view

    def __len__(self) -> int:
        return len(self._ids)

    def __iter__(self) -> Iterator[DangerEntry]:
        with self._lock:
            snapshot = [self._entries[i] for i in self._ids]
        return iter(snapshot)

    def __contains__(self, entry_id: object) -> bool:
        return entry_id in self._entries

    def get(self, entry_id: str) -> DangerEntry:
        """The entry with ``entry_id``; ``KeyError`` if there is none."""
        try:
            return self._entries[entry_id]
        except KeyError:
            raise KeyError(f"entry_id: no danger entry {entry_id!r} in the library") from None

    # -- mutation --------------------------------------------------------------------------
    #
    # Every write runs ``decide`` inside one exclusive store transaction, after the cache
    # has been brought up to date with what other writers committed: the decision (is
    # the id free, which entry is the near-duplicate, what is its encounter count) is
    # made on the store's current rows, never on a stale copy, and the cache changes
    # only once the store has committed.

    def _load(self, entries: Sequence[DangerEntry]) -> None:
        """Rebuild the cache from the store's entries; unchanged entries keep their
        objects. A fresh matrix, so earlier :meth:`embeddings` snapshots stay valid."""
        for i, entry in enumerate(entries):
            check_feature_space(entry, self._encoder_id, self._dim, f"store entry {i}")
        old = self._entries
        self._entries, self._ids, self._row = {}, [], {}
        self._buf = np.empty((0, self._dim), dtype=np.float32)
        for entry in entries:
            kept = old.get(entry.entry_id)
            self._append(kept if kept is not None and kept == entry else entry)

    def _append(self, entry: DangerEntry) -> None:
        n = len(self._ids)
        if n == self._buf.shape[0]:  # grow by doubling: amortised O(D) per add
            grown = np.empty((max(8, 2 * n), self._dim), dtype=np.float32)
            grown[:n] = self._buf[:n]
            self._buf = grown
        self._buf[n] = entry.embedding
        self._entries[entry.entry_id] = entry
        self._row[entry.entry_id] = n
        self._ids.append(entry.entry_id)

    def _put(self, new: DangerEntry) -> None:
        """Put a committed entry into the cache, replacing the one with its id if any."""
        row = self._row.get(new.entry_id)
        if row is None:
            self._append(new)
            return
        old = self._entries[new.entry_id]
        self._entries[new.entry_id] = new
        if new.embedding.tobytes() != old.embedding.tobytes():
            self._buf = self._buf.copy()  # copy-on-write keeps earlier snapshots valid
            self._buf[row] = new.embedding

    @contextmanager
    def _writing(self) -> Iterator[LibraryTransaction | None]:
        """One store write transaction (``None`` without a store) with the cache made
        current first; the caller holds ``self._lock``."""
        if self._store is None:
            yield None
            return
        with self._store.transaction() as tx:
            if tx.others_committed:
                self._load(tx.load_all())
            yield tx

    def _commit(self, decide: Callable[[], DangerEntry]) -> DangerEntry:
        """Write the entry ``decide()`` returns (deciding on current rows) and cache it."""
        with self._lock:
            with self._writing() as tx:
                new = decide()
                if tx is not None:
                    tx.upsert([new])
            self._put(new)
        return new

    def _new(self, entry: DangerEntry) -> DangerEntry:
        if entry.entry_id in self._entries:
            raise ValueError(f"entry.entry_id: {entry.entry_id!r} is already in the library")
        return entry

    def _replaced(self, old: DangerEntry, changes: Mapping[str, Any]) -> DangerEntry:
        new = dataclasses.replace(old, updated_at_s=float(self._clock()), **changes)
        if new.embedding_dim != self._dim:
            raise ValueError(f"embedding: expected dimension {self._dim}, got {new.embedding_dim}")
        return new

    def refresh(self) -> None:
        """Re-read the store, taking in what other writers committed since this library
        last wrote (reads — :meth:`match`, :meth:`get`, iteration — see the cache)."""
        if self._store is not None:
            with self._lock:
                self._load(self._store.load_all())

    def add(self, entry: DangerEntry) -> DangerEntry:
        """Add a new entry (written to the store first); returns it.

        Raises ``LibraryMismatchError`` (a ``ValueError``) naming ``entry.encoder_id``
        or ``entry.embedding`` if it is in another feature space, ``ValueError`` naming
        ``entry.entry_id`` if that id is already present.
        """
        check_feature_space(entry, self._encoder_id, self._dim, "entry")
        return self._commit(lambda: self._new(entry))

    def modify(
        self, entry_id: str, change: Callable[[DangerEntry], Mapping[str, Any]]
    ) -> DangerEntry:
        """Replace attributes of an entry by values computed from its current state.

        ``change(entry)`` gets the entry as the store holds it now (inside the write
        transaction, so no other writer can commit meanwhile) and returns the new
        values by :class:`DangerEntry` attribute name, e.g. ``{"field": f}``. Bumps
        ``updated_at_s`` to ``clock()``; returns the new entry. Unknown id -> ``KeyError``.
        """

        def decide() -> DangerEntry:
            current = self.get(entry_id)
            changes = dict(change(current))
            bad = sorted(str(k) for k in changes if k not in _CHANGEABLE)
            if bad:
                raise ValueError(
                    f"change: returned {bad}, which modify cannot set "
                    f"(it sets {sorted(_CHANGEABLE)}; updated_at_s comes from the clock)"
                )
            return self._replaced(current, changes)

        return self._commit(decide)

    def update(
        self,
        entry_id: str,
        *,
        field: FieldParams | None = None,
        cause_centers_m: ArrayLike | None = None,
        embedding: ArrayLike | None = None,
        description: str | None = None,
        increment_encounter: bool = True,
    ) -> DangerEntry:
        """Replace the given attributes of an entry (``None`` = keep); returns the new entry.

        Bumps ``updated_at_s`` to ``clock()`` and, if ``increment_encounter``, the
        encounter count (of the entry as stored now). Unknown ``entry_id`` -> ``KeyError``.
        """
        given = {
            "field": field,
            "cause_centers_m": cause_centers_m,
            "embedding": embedding,
            "description": description,
        }
        changes = {k: v for k, v in given.items() if v is not None}

        def change(current: DangerEntry) -> dict[str, Any]:
            if increment_encounter:
                return {**changes, "encounter_count": current.encounter_count + 1}
            return changes

        return self.modify(entry_id, change)

    def remove(self, entry_id: str) -> DangerEntry:
        """Remove an entry (from the store first); returns it. Unknown id -> ``KeyError``."""
        with self._lock:
            with self._writing() as tx:
                entry = self.get(entry_id)
                if tx is not None:
                    tx.delete(entry_id)
            row = self._row.pop(entry_id)
            del self._entries[entry_id]
            self._ids.pop(row)
            self._buf = np.delete(self._buf[: len(self._ids) + 1], row, axis=0)
            self._row = {eid: i for i, eid in enumerate(self._ids)}
        return entry

    def add_or_merge(self, entry: DangerEntry, merge_similarity: float = 0.9) -> DangerEntry:
        """Merge ``entry`` into its near-duplicate, or add it; returns the stored entry.

        The near-duplicate is the most similar entry with the same ``signal_kind``; if
        its cosine similarity is >= ``merge_similarity`` that entry is kept (id,
        embedding, description), its encounter count goes up by one and it takes the
        (field, cause centres) pair of whichever of the two has the field with more
        samples (a field is defined on its voxels, so the two travel together). The
        returned entry's id differs from ``entry.entry_id`` exactly when it merged.
        The match and the merge see the store's current rows, so merges from several
        processes into one entry all count.
        """
        sim_bound = float(merge_similarity)
        if not -1.0 <= sim_bound <= 1.0:
            raise ValueError(f"merge_similarity: must be in [-1, 1], got {merge_similarity!r}")
        check_feature_space(entry, self._encoder_id, self._dim, "entry")

        def decide() -> DangerEntry:
            hits = self.match(entry.embedding, k=1, signal_kind=entry.signal_kind)[0]
            if not hits or hits[0].similarity < sim_bound:
                return self._new(entry)
            old = hits[0].entry
            changes: dict[str, Any] = {"encounter_count": old.encounter_count + 1}
            old_n = 0 if old.field is None else old.field.n_samples
            new_n = 0 if entry.field is None else entry.field.n_samples
            if new_n > old_n:
                changes["field"] = entry.field
                changes["cause_centers_m"] = entry.cause_centers_m
            return self._replaced(old, changes)

        return self._commit(decide)

    # -- matching --------------------------------------------------------------------------

    def match_indices(
        self, query_embeddings: ArrayLike, k: int = 5, *, signal_kind: str | None = None
    ) -> tuple[NDArray[np.intp], NDArray[np.float32]]:
        """Vectorised cosine top-k: (Q, k') row indices into :meth:`embeddings` and
        their similarities, best first, with k' = min(k, K[kind]).

        ``query_embeddings`` is (Q, D) or (D,); queries are L2-normalised here.
        ``signal_kind`` restricts the candidates to entries of that signal.
        """
        q32 = unit_queries(query_embeddings, self._dim)
        with self._lock:
            mat = self._buf[: len(self._ids)]
            mask = None
            if signal_kind is not None:
                kinds = np.array([self._entries[i].signal_kind for i in self._ids], dtype=object)
                mask = np.asarray(kinds == signal_kind, dtype=bool).reshape(-1)
        return cosine_top_k(q32, mat, k, mask)

    def match(
        self,
        query_embeddings: ArrayLike,
        k: int = 5,
        min_similarity: float = -1.0,
        *,
        signal_kind: str | None = None,
    ) -> list[list[Match]]:
        """Top-k library entries per query by cosine similarity, best first.

        ``query_embeddings`` is (Q, D) or a single (D,) query (-> one list). Hits with
        similarity below ``min_similarity`` are dropped; an empty library gives Q
        empty lists.
        """
        bound = float(min_similarity)
        if not np.isfinite(bound):
            raise ValueError(f"min_similarity: must be finite, got {min_similarity!r}")
        with self._lock:
            idx, sims = self.match_indices(query_embeddings, k, signal_kind=signal_kind)
            entries = [self._entries[i] for i in self._ids]
        keep = sims >= bound
        return [
            [Match(entries[j], float(s)) for j, s in zip(row_i[ok], row_s[ok], strict=True)]
            for row_i, row_s, ok in zip(idx, sims, keep, strict=True)
        ]

    def close(self) -> None:
        """Close the store, if any."""
        if self._store is not None:
            self._store.close()

    def __enter__(self) -> DangerLibrary:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"DangerLibrary(encoder_id={self._encoder_id!r}, embedding_dim={self._dim}, "
            f"entries={len(self)}, store={self._store!r})"
        )
