"""Voxel keys, the sorted key index and the bounded voxel store."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.mapping.instances import voxel_components
from dfm2.mapping.voxel_keys import (
    KEY_OFFSET,
    KeyIndex,
    group_keys,
    key_centers,
    pack_keys,
    unpack_keys,
    voxel_coords,
)
from dfm2.mapping.voxel_store import VoxelStore


def test_pack_unpack_round_trip_and_lexicographic_order() -> None:
    rng = np.random.default_rng(0)
    ijk = rng.integers(-KEY_OFFSET, KEY_OFFSET, size=(2000, 3))
    ijk[:4] = [[-KEY_OFFSET] * 3, [KEY_OFFSET - 1] * 3, [0, 0, 0], [-1, -1, -1]]
    keys = pack_keys(ijk)
    np.testing.assert_array_equal(unpack_keys(keys), ijk)
    order = np.argsort(keys)
    np.testing.assert_array_equal(order, np.lexsort((ijk[:, 2], ijk[:, 1], ijk[:, 0])))
    np.testing.assert_allclose(
        key_centers(pack_keys(np.array([[0, -1, 2]])), 0.2), [[0.1, -0.1, 0.5]]
    )


def test_voxel_coords_floor_and_range_check() -> None:
    np.testing.assert_array_equal(voxel_coords(np.array([[0.19, -0.01, 0.2]]), 0.2), [[0, -1, 1]])
    with pytest.raises(ValueError, match="^pts"):
        voxel_coords(np.array([[1e7, 0.0, 0.0]]), 0.2, "pts")


def test_group_keys_groups_equal_keys() -> None:
    keys = np.array([5, 3, 5, 1, 3, 5], np.int64)
    g = group_keys(keys)
    np.testing.assert_array_equal(g.keys, [1, 3, 5])
    np.testing.assert_array_equal(g.counts, [1, 2, 3])
    np.testing.assert_array_equal(keys[g.order], [1, 3, 3, 5, 5, 5])
    np.testing.assert_array_equal(g.group_of_sorted, [0, 1, 1, 2, 2, 2])
    assert group_keys(np.zeros(0, np.int64)).keys.size == 0


def test_key_index_lookup_insert_merge_remove() -> None:
    rng = np.random.default_rng(1)
    idx = KeyIndex()
    truth: dict[int, int] = {}
    pool = rng.choice(10**9, size=30_000, replace=False).astype(np.int64)
    row = 0
    for batch in np.array_split(pool, 12):  # crosses the delta → main merge threshold
        batch = np.sort(batch)
        rows = np.arange(row, row + batch.size)
        idx.insert(batch, rows)
        truth.update(zip(batch.tolist(), rows.tolist(), strict=True))
        row += batch.size
    assert len(idx) == len(truth) and idx.main_keys.size > 0
    probe = np.r_[pool[::7], np.array([-5, 10**9 + 1])]
    want = [truth.get(int(k), -1) for k in probe]
    np.testing.assert_array_equal(idx.lookup(probe), want)
    gone = np.sort(pool[::3])
    idx.remove(gone)
    assert len(idx) == len(truth) - gone.size
    assert np.all(idx.lookup(gone) == -1)
    kept = np.setdiff1d(pool, gone)
    np.testing.assert_array_equal(idx.lookup(kept), [truth[int(k)] for k in kept])


def test_store_reuses_freed_rows_and_never_evicts_touched_voxels() -> None:
    store = VoxelStore(max_voxels=4, eviction="least_recently_updated", evict_fraction=0.0)
    store.add_column("value", (), np.float32, -1.0)
    rows, new = store.upsert(np.array([10, 20, 30, 40]), 1.0, np.ones(4, np.int64), "x")
    assert new.all() and len(store) == 4
    store.column("value")[rows] = 7.0
    rows2, new2 = store.upsert(np.array([10, 50]), 2.0, np.ones(2, np.int64), "x")
    assert not new2[0] and new2[1] and rows2[0] == rows[0]
    assert rows2[1] == rows[1]  # key 20 (oldest untouched, lowest row) evicted, row reused
    assert store.column("value")[rows2[1]] == -1.0  # reused rows start from the fill value
    assert store.index.lookup(np.array([20]))[0] == -1
    assert len(store) == 4
    with pytest.raises(ValueError, match="^x"):
        store.upsert(np.arange(5), 3.0, np.ones(5, np.int64), "x")


def test_voxel_components_connectivity() -> None:
    ijk = np.array([[0, 0, 0], [1, 1, 1], [1, 1, 0], [5, 5, 5]])
    assert len(np.unique(voxel_components(ijk, 26))) == 2
    assert len(np.unique(voxel_components(ijk, 18))) == 2  # (1,1,0)–(0,0,0) share an edge
    assert len(np.unique(voxel_components(ijk, 6))) == 3
    assert voxel_components(np.zeros((0, 3), np.int64)).size == 0
