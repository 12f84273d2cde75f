"""Several writers on one library file: no update is lost, no stale copy is written back."""

from __future__ import annotations

import dataclasses
import multiprocessing
from pathlib import Path

import numpy as np
import pytest
from library_factories import DIM, ENCODER_ID, make_entries, make_entry, stored

from dfm2.library import DangerEntry, DangerLibrary, SqliteLibraryStore

N_PROCESSES = 4
N_MERGES = 200  # per process


def _base_entry() -> DangerEntry:
    """The entry every writer merges into (no field yet, so the first merge brings one)."""
    entry = make_entry(np.random.default_rng(0), 0, fitted=False, n_voxels=2)
    return dataclasses.replace(entry, entry_id="base-fan", encounter_count=1)


def _merges(writer: int, base: DangerEntry) -> list[DangerEntry]:
    """Writer ``writer``'s near-duplicates of ``base`` (cosine ~ 0.99), each with a
    field of a different sample count (distinct across writers: 1 + 1000·writer + k)."""
    rng = np.random.default_rng(100 + writer)
    return [
        make_entry(
            rng,
            k,
            embedding=base.embedding + 0.02 * rng.normal(size=DIM),
            n_samples=1 + 1000 * writer + int(rng.integers(0, 1000)),
        )
        for k in range(N_MERGES)
    ]


def _merge_worker(db: str, writer: int) -> None:
    """A spawned process: its own store and library on ``db``, N_MERGES merges."""
    store = SqliteLibraryStore(db, ENCODER_ID, DIM, timeout_s=120.0)
    with DangerLibrary(ENCODER_ID, DIM, store) as library:
        base = library.get("base-fan")
        for entry in _merges(writer, base):
            if library.add_or_merge(entry, merge_similarity=0.9).entry_id != "base-fan":
                raise AssertionError(f"writer {writer}: {entry.entry_id} did not merge")


def _without_time(entry: DangerEntry) -> dict:
    data = entry.to_dict()
    del data["updated_at_s"]  # wall clock of the last merge
    return data


def test_four_processes_merging_into_one_entry_lose_no_merge(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    base = stored(db, [_base_entry()])[0]
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_merge_worker, args=(str(db), w)) for w in range(N_PROCESSES)]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join(timeout=120)
    assert [proc.exitcode for proc in procs] == [0] * N_PROCESSES

    # the same merges, one after the other, in one in-memory library
    sequential = DangerLibrary(ENCODER_ID, DIM)
    sequential.add(base)
    for writer in range(N_PROCESSES):
        for entry in _merges(writer, base):
            sequential.add_or_merge(entry, merge_similarity=0.9)
    want = sequential.get("base-fan")
    assert want.encounter_count == 1 + N_PROCESSES * N_MERGES == 801

    with SqliteLibraryStore.open_existing(db) as store:
        (got,) = store.load_all()
    assert got.encounter_count == 801
    assert got.field is not None and got.field.n_samples == max(
        e.field.n_samples for w in range(N_PROCESSES) for e in _merges(w, base)
    )
    assert _without_time(got) == _without_time(want)  # field, centres, description, ...


def _two_writers(db: Path) -> tuple[DangerLibrary, DangerLibrary]:
    """Two libraries on one file through two connections (as two processes would)."""
    return tuple(  # type: ignore[return-value]
        DangerLibrary(ENCODER_ID, DIM, SqliteLibraryStore(db, ENCODER_ID, DIM)) for _ in range(2)
    )


def test_a_stale_copy_does_not_overwrite_another_writers_change(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    base = stored(db, [_base_entry()])[0]
    a, b = _two_writers(db)
    moved = np.array([[1.0, 2.0, 0.5], [1.5, 2.0, 0.5]])
    a.update("base-fan", description="moved fan", cause_centers_m=moved)  # count 2
    # b still holds the count-1 copy without the new description and centres
    assert b.get("base-fan").description == base.description
    weak = make_entry(np.random.default_rng(7), 1, embedding=base.embedding, fitted=False)
    merged = b.add_or_merge(weak)  # no field: keeps the entry's centres
    assert merged.entry_id == "base-fan" and merged.encounter_count == 3
    assert merged.description == "moved fan"
    assert np.array_equal(merged.cause_centers_m, moved)
    assert b.get("base-fan") is merged  # b's cache holds what it wrote
    assert b.update("base-fan").encounter_count == 4
    assert a.modify("base-fan", lambda e: {"label": f"seen {e.encounter_count}x"}).label == (
        "seen 4x"
    )
    for bad in ({"entry_id": "other"}, {"colour": "red"}):
        with pytest.raises(ValueError, match=rf"^change: returned \['{next(iter(bad))}'\]"):
            a.modify("base-fan", lambda e, bad=bad: bad)
    a.close()
    b.close()
    with SqliteLibraryStore.open_existing(db) as store:
        (saved,) = store.load_all()
    assert (saved.encounter_count, saved.description, saved.label) == (4, "moved fan", "seen 4x")
    assert np.array_equal(saved.cause_centers_m, moved)


def test_merges_and_adds_see_entries_another_writer_committed(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    a, b = _two_writers(db)
    first, other = make_entries(2, seed=3)
    a.add(first)
    assert first.entry_id not in b  # b has not read since
    near = make_entry(np.random.default_rng(4), 5, embedding=first.embedding, fitted=False)
    assert b.add_or_merge(near).entry_id == first.entry_id  # merged, not a duplicate
    assert len(b) == 1 and b.get(first.entry_id).encounter_count == first.encounter_count + 1
    a.add(other)
    with pytest.raises(ValueError, match=r"^entry\.entry_id: .* already in the library"):
        b.add(other)  # b learns of it inside its write transaction
    b.remove(other.entry_id)
    with pytest.raises(KeyError, match=other.entry_id):
        a.remove(other.entry_id)  # removed by b meanwhile: a learns it inside the transaction
    assert a.entry_ids == b.entry_ids == (first.entry_id,)
    a.close()
    b.close()


def test_refresh_takes_in_other_writers_and_keeps_unchanged_objects(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    a, b = _two_writers(db)
    entries = make_entries(3, seed=8)
    for entry in entries:
        a.add(entry)
    b.refresh()
    kept = b.get(entries[0].entry_id)
    snapshot = b.embeddings()
    frozen = snapshot.copy()
    a.update(entries[1].entry_id, embedding=np.ones(DIM))
    a.remove(entries[2].entry_id)
    b.refresh()
    assert b.entry_ids == a.entry_ids == (entries[0].entry_id, entries[1].entry_id)
    assert b.get(entries[0].entry_id) is kept  # unchanged: the same object
    assert b.get(entries[1].entry_id) == a.get(entries[1].entry_id)
    np.testing.assert_allclose(b.embeddings()[1], np.full(DIM, DIM**-0.5), rtol=1e-6)
    assert np.array_equal(snapshot, frozen)  # an earlier snapshot is untouched
    a.close()
    b.close()


def test_a_transaction_says_whether_another_connection_committed(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    one = SqliteLibraryStore(db, ENCODER_ID, DIM)
    two = SqliteLibraryStore(db, ENCODER_ID, DIM)
    one.load_all()
    with one.transaction() as tx:
        assert not tx.others_committed
        tx.upsert(make_entries(1, seed=1))
    with one.transaction() as tx:
        assert not tx.others_committed  # its own commit does not count
    two.upsert(make_entries(2, seed=2))
    with one.transaction() as tx:
        assert tx.others_committed
        assert len(tx.load_all()) == 3
    with one.transaction() as tx:
        assert not tx.others_committed
    with pytest.raises(RuntimeError, match="boom"), one.transaction() as tx:
        tx.delete(make_entries(1, seed=1)[0].entry_id)
        raise RuntimeError("boom")
    assert len(two.load_all()) == 3  # rolled back
    one.close()
    two.close()


def test_a_read_only_store_changes_no_byte_and_refuses_writes(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    entries = stored(db, make_entries(4, seed=9))
    before = db.read_bytes()
    with SqliteLibraryStore.open_existing(db, read_only=True) as store:
        assert store.load_all() == entries
        with pytest.raises(ValueError, match=rf"^path: cannot write library {db}"):
            store.upsert(entries[:1])
        with pytest.raises(ValueError, match="cannot write library"):
            store.delete(entries[0].entry_id)
        library = DangerLibrary(ENCODER_ID, DIM, store)
        with pytest.raises(ValueError, match="cannot write library"):
            library.update(entries[0].entry_id)
        assert library.get(entries[0].entry_id) == entries[0]  # cache unchanged
    assert db.read_bytes() == before
    wal = tmp_path / "lib.db-wal"  # SQLite's reader may create an empty WAL: no data in it
    assert not wal.exists() or wal.stat().st_size == 0


def test_a_writer_that_cannot_get_the_lock_fails_naming_the_file(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    holder = SqliteLibraryStore(db, ENCODER_ID, DIM)
    waiter = DangerLibrary(ENCODER_ID, DIM, SqliteLibraryStore(db, ENCODER_ID, DIM, timeout_s=0.2))
    entry = make_entries(1, seed=4)[0]
    with holder.transaction() as tx:  # another writer holds the write lock
        with pytest.raises(ValueError, match=rf"^path: cannot write library {db} .*locked"):
            waiter.add(entry)
        tx.upsert(make_entries(2, seed=5))
    assert len(waiter) == 0
    assert waiter.add(entry) is entry  # once the lock is free
    assert len(waiter) == 3  # and it took in the holder's two entries on the way
    holder.close()
    waiter.close()
