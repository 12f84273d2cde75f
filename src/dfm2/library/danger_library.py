"""The danger library Ω_t: remembered adversities, matched by cosine similarity (§IV-A).

The library keeps its entries in memory, stacked as a (K, D) float32 matrix of
unit embeddings so that matching Q queries is one (Q, D)·(D, K) product, and
writes every change through to an optional persistent :class:`LibraryStore`
*before* changing memory (if the store refuses, the library is unchanged).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2.disturbance.base import FieldParams
from dfm2.library.base import (
    LibraryMismatchError,
    LibraryStore,
    check_feature_space,
    checked_space,
)
from dfm2.library.entry import DangerEntry
from dfm2.library.matching import cosine_top_k, unit_queries
from dfm2.perception.base import FixedFeatureSpace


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
            for i, entry in enumerate(store.load_all()):
                check_feature_space(entry, encoder_id, self._dim, f"store entry {i}")
                self._append(entry)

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

    def add(self, entry: DangerEntry) -> DangerEntry:
        """Add a new entry (written to the store first); returns it.

        Raises ``LibraryMismatchError`` (a ``ValueError``) naming ``entry.encoder_id``
        or ``entry.embedding`` if it is in another feature space, ``ValueError`` naming
        ``entry.entry_id`` if that id is already present.
        """
        check_feature_space(entry, self._encoder_id, self._dim, "entry")
        with self._lock:
            if entry.entry_id in self._entries:
                raise ValueError(f"entry.entry_id: {entry.entry_id!r} is already in the library")
            if self._store is not None:
                self._store.upsert([entry])
            self._append(entry)
        return entry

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
        encounter count. Unknown ``entry_id`` -> ``KeyError``.
        """
        changes: dict[str, Any] = {}
        if field is not None:
            changes["field"] = field
        if cause_centers_m is not None:
            changes["cause_centers_m"] = cause_centers_m
        if embedding is not None:
            changes["embedding"] = embedding
        if description is not None:
            changes["description"] = description
        with self._lock:
            old = self.get(entry_id)
            if increment_encounter:
                changes["encounter_count"] = old.encounter_count + 1
            return self._replace(old, changes)

    def _replace(self, old: DangerEntry, changes: dict[str, Any]) -> DangerEntry:
        new = dataclasses.replace(old, updated_at_s=float(self._clock()), **changes)
        if new.embedding_dim != self._dim:
            raise ValueError(f"embedding: expected dimension {self._dim}, got {new.embedding_dim}")
        if self._store is not None:
            self._store.upsert([new])
        self._entries[new.entry_id] = new
        if "embedding" in changes:  # copy-on-write keeps earlier snapshots valid
            self._buf = self._buf.copy()
            self._buf[self._row[new.entry_id]] = new.embedding
        return new

    def remove(self, entry_id: str) -> DangerEntry:
        """Remove an entry (from the store first); returns it. Unknown id -> ``KeyError``."""
        with self._lock:
            entry = self.get(entry_id)
            if self._store is not None:
                self._store.delete(entry_id)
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
        """
        sim_bound = float(merge_similarity)
        if not -1.0 <= sim_bound <= 1.0:
            raise ValueError(f"merge_similarity: must be in [-1, 1], got {merge_similarity!r}")
        check_feature_space(entry, self._encoder_id, self._dim, "entry")
        with self._lock:
            hits = self.match(entry.embedding, k=1, signal_kind=entry.signal_kind)[0]
            if not hits or hits[0].similarity < sim_bound:
                return self.add(entry)
            old = hits[0].entry
            changes: dict[str, Any] = {"encounter_count": old.encounter_count + 1}
            old_n = 0 if old.field is None else old.field.n_samples
            new_n = 0 if entry.field is None else entry.field.n_samples
            if new_n > old_n:
                changes["field"] = entry.field
                changes["cause_centers_m"] = entry.cause_centers_m
            return self._replace(old, changes)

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
