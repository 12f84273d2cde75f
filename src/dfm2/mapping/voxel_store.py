"""Bounded sparse voxel storage shared by the semantic and occupancy maps.

Keys and the key → row index: :mod:`dfm2.mapping.voxel_keys`.

Rows: per-voxel data lives in capacity-sized column arrays (grown by doubling up
to ``max_voxels``); evicted rows go to a free list and are reused, so eviction
never copies the (large) feature column.

Eviction: when a batch would take the map over ``max_voxels``, voxels not touched
by the batch are evicted in order of the policy's priority (lowest first, ties by
lowest row), down to ``(1 - evict_fraction) · max_voxels`` so eviction (O(n)) runs
rarely. Policies: ``"least_recently_updated"`` (oldest update stamp) and
``"fewest_hits"`` (fewest integrated points).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dfm2.mapping.voxel_keys import KeyIndex

EVICTION_POLICIES: dict[str, str] = {"least_recently_updated": "stamp", "fewest_hits": "hits"}


class VoxelStore:
    """Bounded key → row table with named per-row column arrays.

    Built-in columns: ``keys`` (int64), ``stamp`` (float64, last update), ``hits``
    (int64, points integrated) and ``alive`` (bool). Callers add theirs with
    :meth:`add_column`; arrays returned by :meth:`column` span the capacity, valid
    where ``alive``.
    """

    def __init__(
        self, max_voxels: int, eviction: str, evict_fraction: float, initial_capacity: int = 1024
    ) -> None:
        self.max_voxels = int(max_voxels)
        self.priority = EVICTION_POLICIES[eviction]
        self.evict_fraction = float(evict_fraction)
        cap = max(1, min(int(initial_capacity), self.max_voxels))
        self.index = KeyIndex()
        self._specs: dict[str, tuple[tuple[int, ...], np.dtype, float]] = {}
        self._arrays: dict[str, np.ndarray] = {}
        for name, dtype, fill in (
            ("keys", np.int64, 0),
            ("stamp", np.float64, -np.inf),
            ("hits", np.int64, 0),
            ("alive", np.bool_, 0),
        ):
            self.add_column(name, (), dtype, fill, capacity=cap)
        self._free = np.zeros(0, np.int64)
        self._hi = 0  # rows [0, _hi) have been handed out at least once
        self.version = 0  # bumped on every change (lazy caches key on it)

    def __len__(self) -> int:
        return len(self.index)

    @property
    def capacity(self) -> int:
        return int(self._arrays["keys"].shape[0])

    @property
    def rows_used(self) -> int:
        """Rows [0, rows_used) have been handed out (alive or freed; all initialised)."""
        return self._hi

    @property
    def nbytes(self) -> int:
        """Bytes of all column arrays (at capacity), the free list and the index."""
        cols = sum(a.nbytes for a in self._arrays.values())
        return int(cols + self._free.nbytes + self.index.nbytes)

    def bytes_per_row(self) -> int:
        """Column bytes per voxel row, plus 16 for its index entry."""
        return int(sum(a.itemsize * int(np.prod(a.shape[1:])) for a in self._arrays.values()) + 16)

    def add_column(
        self,
        name: str,
        tail: tuple[int, ...],
        dtype: type | np.dtype,
        fill: float,
        capacity: int | None = None,
    ) -> None:
        """Add (or re-shape, keeping the overlapping part) a per-row column."""
        cap = self.capacity if capacity is None else capacity
        arr = np.full((cap, *tail), fill, dtype=dtype)
        old = self._arrays.get(name)
        if old is not None:
            common = tuple(slice(0, min(a, b)) for a, b in zip(old.shape, arr.shape, strict=True))
            arr[common] = old[common]
        self._specs[name] = (tuple(tail), np.dtype(dtype), fill)
        self._arrays[name] = arr

    def replace_column(self, name: str, arr: np.ndarray, fill: float) -> None:
        """Swap in a (capacity, *tail) array for column ``name``."""
        if arr.shape[0] != self.capacity:
            raise ValueError(f"{name}: expected {self.capacity} rows, got {arr.shape[0]}")
        self._specs[name] = (tuple(arr.shape[1:]), arr.dtype, fill)
        self._arrays[name] = arr
        self.version += 1

    def column(self, name: str) -> np.ndarray:
        return self._arrays[name]

    def active_rows(self) -> NDArray[np.int64]:
        """(n,) rows holding a voxel, ascending."""
        return np.flatnonzero(self._arrays["alive"][: self._hi]).astype(np.int64)

    def _grow(self, needed: int) -> None:
        cap = self.capacity
        if needed <= cap:
            return
        new_cap = min(max(2 * cap, needed), self.max_voxels)
        for name, arr in self._arrays.items():
            tail, dtype, _ = self._specs[name]
            grown = np.empty((new_cap, *tail), dtype=dtype)  # rows >= _hi are set on use
            grown[:cap] = arr
            self._arrays[name] = grown

    def remove_rows(self, rows: NDArray[np.int64]) -> None:
        """Free ``rows`` (must be alive) and drop their keys from the index."""
        if rows.size == 0:
            return
        self.index.remove(np.sort(self._arrays["keys"][rows]))
        self._arrays["alive"][rows] = False
        self._free = np.concatenate([self._free, rows.astype(np.int64)])
        self.version += 1

    def _evict(self, k: int, protected: NDArray[np.int64]) -> None:
        """Evict the ``k`` lowest-priority alive rows not in ``protected`` (O(n))."""
        if k <= 0:
            return
        alive = self._arrays["alive"][: self._hi].copy()
        alive[protected] = False
        cand = np.flatnonzero(alive)
        pri = self._arrays[self.priority][cand]
        if k < cand.size:
            kth = np.partition(pri, k - 1)[k - 1]
            below = pri < kth
            ties = np.flatnonzero(pri == kth)[: k - int(below.sum())]
            cand = np.concatenate([cand[below], cand[ties]])
        self.remove_rows(cand.astype(np.int64))

    def upsert(
        self, keys: NDArray[np.int64], stamp: float, counts: NDArray[np.int64], name: str
    ) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Rows of sorted unique ``keys``, creating missing voxels (evicting if needed).

        Sets ``stamp`` and adds ``counts`` to ``hits`` of every row. New rows get each
        column's fill value. Returns ``(rows, is_new)``; ``ValueError`` naming
        ``name`` if one batch spans more than ``max_voxels`` voxels.
        """
        if keys.size > self.max_voxels:
            raise ValueError(
                f"{name}: one batch spans {keys.size} voxels > max_voxels={self.max_voxels}"
            )
        rows = self.index.lookup(keys)
        new = rows < 0
        m, n = int(new.sum()), len(self)
        if n + m > self.max_voxels:
            goal = int(self.max_voxels * (1.0 - self.evict_fraction))
            keep = max(goal - m, keys.size - m, 0)
            self._evict(n - keep, rows[~new])
        if m:
            n_free = min(m, self._free.size)
            fresh = np.arange(self._hi, self._hi + m - n_free, dtype=np.int64)
            new_rows = np.concatenate([self._free[:n_free], fresh])
            self._free = self._free[n_free:]
            self._grow(self._hi + fresh.size)
            self._hi += fresh.size
            for col, (_, _, fill) in self._specs.items():
                self._arrays[col][new_rows] = fill
            self._arrays["keys"][new_rows] = keys[new]
            self._arrays["alive"][new_rows] = True
            self.index.insert(keys[new], new_rows)
            rows[new] = new_rows
        self._arrays["stamp"][rows] = stamp
        self._arrays["hits"][rows] += counts
        self.version += 1
        return rows, new

    def state(self, columns: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Compact copies (alive rows, row order) of the built-ins and ``columns``."""
        rows = self.active_rows()
        names = ("keys", "stamp", "hits", *columns)
        return {name: self._arrays[name][rows] for name in names}

    def load_state(self, state: dict[str, np.ndarray], name: str) -> None:
        """Replace the content with a :meth:`state` dict (``ValueError`` naming ``name``)."""
        keys = np.asarray(state["keys"], dtype=np.int64)
        n = keys.size
        if n > self.max_voxels or np.unique(keys).size != n:
            raise ValueError(
                f"{name}: keys must be unique and at most max_voxels={self.max_voxels}"
            )
        self._grow(max(n, 1))
        for col, arr in state.items():
            tail = self._specs[col][0]
            if arr.shape != (n, *tail):
                raise ValueError(f"{name}: column {col!r} has shape {arr.shape}, want {(n, *tail)}")
            self._arrays[col][:n] = arr
        self._arrays["alive"][:n] = True
        self._hi = n
        order = np.argsort(keys, kind="stable")
        self.index = KeyIndex(keys[order], order.astype(np.int64))
        self.version += 1
