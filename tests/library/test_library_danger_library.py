"""DangerLibrary: cosine top-k against brute force, merging, updates, write-through."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from library_factories import DIM, ENCODER_ID, make_entries, make_entry

from dfm2.library import DangerLibrary, LibraryMismatchError, SqliteLibraryStore


class Clock:
    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        self.t += 1.0
        return self.t


def _library(n: int, seed: int = 0, **kwargs: object) -> DangerLibrary:
    lib = DangerLibrary(ENCODER_ID, DIM, **kwargs)  # type: ignore[arg-type]
    for entry in make_entries(n, seed=seed):
        lib.add(entry)
    return lib


def _brute_force(lib: DangerLibrary, queries: np.ndarray) -> np.ndarray:
    mat = np.stack([e.embedding.astype(np.float64) for e in lib])
    q = queries / np.linalg.norm(queries, axis=1, keepdims=True)
    return q @ mat.T


@pytest.mark.parametrize("k", [1, 3, 7, 40, 100])
def test_match_equals_brute_force(k: int) -> None:
    lib = _library(40)
    queries = np.random.default_rng(1).normal(size=(9, DIM)) * 3.0
    sims = _brute_force(lib, queries)
    result = lib.match(queries, k=k)
    assert len(result) == 9
    for qi, hits in enumerate(result):
        want = np.argsort(-sims[qi], kind="stable")[: min(k, 40)]
        assert [h.entry.entry_id for h in hits] == [lib.entry_ids[j] for j in want]
        np.testing.assert_allclose([h.similarity for h in hits], sims[qi, want], atol=1e-6)


def test_single_query_shapes_and_min_similarity() -> None:
    lib = _library(12)
    q = np.random.default_rng(2).normal(size=DIM)
    as_vector = lib.match(q, k=4)
    as_row = lib.match(q[None, :], k=4)
    assert len(as_vector) == len(as_row) == 1
    assert [m.entry.entry_id for m in as_vector[0]] == [m.entry.entry_id for m in as_row[0]]
    target = lib.get(lib.entry_ids[5])
    best = lib.match(target.embedding, k=1)[0][0]
    assert best.entry is target
    assert best.similarity == pytest.approx(1.0, abs=1e-6)
    sims = _brute_force(lib, q[None, :])[0]
    bound = float(np.sort(sims)[-3]) - 1e-6  # exactly 3 entries are above this
    assert len(lib.match(q, k=10, min_similarity=bound)[0]) == 3


def test_empty_library_and_empty_query_batch() -> None:
    lib = DangerLibrary(ENCODER_ID, DIM)
    assert lib.match(np.ones(DIM)) == [[]]
    assert lib.match(np.ones((3, DIM)), k=2) == [[], [], []]
    assert lib.match(np.empty((0, DIM))) == []
    assert lib.embeddings().shape == (0, DIM)
    assert lib.entry_ids == ()


def test_match_refuses_bad_queries() -> None:
    lib = _library(3)
    with pytest.raises(ValueError, match="^query_embeddings"):
        lib.match(np.ones(DIM + 1))
    with pytest.raises(ValueError, match="^query_embeddings: rows \\[1\\]"):
        lib.match(np.vstack([np.ones(DIM), np.zeros(DIM)]))
    with pytest.raises(ValueError, match="^k"):
        lib.match(np.ones(DIM), k=0)


def test_signal_kind_filter() -> None:
    rng = np.random.default_rng(3)
    lib = DangerLibrary(ENCODER_ID, DIM)
    emb = rng.normal(size=DIM)
    lib.add(make_entry(rng, 0, embedding=emb, signal_kind="cov_trace"))
    far = lib.add(make_entry(rng, 1, signal_kind="tracking_error"))
    hits = lib.match(emb, k=5, signal_kind="tracking_error")[0]
    assert [h.entry.entry_id for h in hits] == [far.entry_id]
    assert lib.match(emb, k=5, signal_kind="battery")[0] == []


def test_embeddings_matrix_and_snapshots() -> None:
    lib = _library(5)
    snapshot, ids = lib.embeddings(), lib.entry_ids
    assert snapshot.shape == (5, DIM) and snapshot.dtype == np.float32
    for row, entry_id in zip(snapshot, ids, strict=True):
        assert row.tobytes() == lib.get(entry_id).embedding.tobytes()
    frozen = snapshot.copy()
    lib.add(make_entry(np.random.default_rng(9), 77))
    lib.update(ids[0], embedding=np.ones(DIM))
    lib.remove(ids[1])
    assert np.array_equal(snapshot, frozen)  # earlier snapshot untouched
    assert lib.embeddings().shape == (5, DIM)
    assert lib.entry_ids[0] == ids[0]
    np.testing.assert_allclose(lib.embeddings()[0], np.full(DIM, 1 / np.sqrt(DIM)), rtol=1e-6)


def test_add_refuses_other_feature_spaces_and_duplicates() -> None:
    lib = _library(2)
    rng = np.random.default_rng(4)
    with pytest.raises(ValueError, match=r"^entry\.embedding: .*dimension 8"):
        lib.add(make_entry(rng, 10, dim=8))
    with pytest.raises(LibraryMismatchError, match=r"^entry\.encoder_id"):
        lib.add(make_entry(rng, 11, encoder_id="other"))
    with pytest.raises(ValueError, match=r"^entry\.entry_id"):
        lib.add(lib.get(lib.entry_ids[0]))
    assert len(lib) == 2


def test_update_get_remove() -> None:
    clock = Clock()
    lib = _library(3, clock=clock)
    entry_id = lib.entry_ids[1]
    old = lib.get(entry_id)
    centers = np.arange(6.0).reshape(2, 3)
    new = lib.update(entry_id, cause_centers_m=centers, description="big fan")
    assert new.updated_at_s == 1001.0
    assert new.encounter_count == old.encounter_count + 1
    assert new.description == "big fan" and new.created_at_s == old.created_at_s
    assert np.array_equal(new.cause_centers_m, centers)
    assert lib.get(entry_id) is new
    same = lib.update(entry_id, increment_encounter=False)
    assert same.encounter_count == new.encounter_count and same.updated_at_s == 1002.0
    with pytest.raises(ValueError, match="^embedding: expected dimension"):
        lib.update(entry_id, embedding=np.ones(DIM + 1))
    assert lib.get(entry_id) is same
    with pytest.raises(KeyError, match="no danger entry 'nope'"):
        lib.update("nope")
    with pytest.raises(KeyError, match="nope"):
        lib.get("nope")
    assert lib.remove(entry_id) is same
    assert entry_id not in lib and len(lib) == 2
    with pytest.raises(KeyError):
        lib.remove(entry_id)


def test_add_or_merge_merges_near_duplicates_and_adds_distinct() -> None:
    clock = Clock()
    rng = np.random.default_rng(5)
    lib = DangerLibrary(ENCODER_ID, DIM, clock=clock)
    base = rng.normal(size=DIM)
    first = lib.add_or_merge(make_entry(rng, 0, embedding=base, n_samples=30))
    assert len(lib) == 1 and first.entry_id in lib
    # near duplicate (cos ~ 0.99) with a better-supported field: merged, field taken
    near = make_entry(rng, 1, embedding=base + 0.1 * rng.normal(size=DIM), n_samples=80)
    merged = lib.add_or_merge(near, merge_similarity=0.9)
    assert len(lib) == 1
    assert merged.entry_id == first.entry_id
    assert merged.embedding.tobytes() == first.embedding.tobytes()
    assert merged.encounter_count == first.encounter_count + 1
    assert merged.field == near.field
    assert np.array_equal(merged.cause_centers_m, near.cause_centers_m)
    assert merged.updated_at_s == 1001.0
    # near duplicate with a weaker field: merged, field and voxels kept
    weak = make_entry(rng, 2, embedding=base, n_samples=5)
    kept = lib.add_or_merge(weak)
    assert len(lib) == 1 and kept.field == near.field
    assert kept.encounter_count == merged.encounter_count + 1
    # same embedding but another signal: a separate entry
    other_signal = make_entry(rng, 3, embedding=base, signal_kind="cov_trace")
    assert lib.add_or_merge(other_signal).entry_id == other_signal.entry_id
    # a distinct hazard: added
    distinct = make_entry(rng, 4)
    assert lib.add_or_merge(distinct).entry_id == distinct.entry_id
    assert len(lib) == 3
    with pytest.raises(ValueError, match="^merge_similarity"):
        lib.add_or_merge(distinct, merge_similarity=1.5)


def test_write_through_and_reload(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    clock = Clock()
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        lib = DangerLibrary(ENCODER_ID, DIM, store, clock=clock)
        entries = [lib.add(e) for e in make_entries(4, seed=6)]
        lib.update(entries[0].entry_id, description="moved")
        lib.remove(entries[2].entry_id)
        merged = lib.add_or_merge(
            make_entry(np.random.default_rng(1), 9, embedding=entries[3].embedding)
        )
        snapshot = list(lib)
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        again = DangerLibrary(ENCODER_ID, DIM, store)
        assert list(again) == snapshot
        assert again.get(merged.entry_id).encounter_count == entries[3].encounter_count + 1
        assert np.array_equal(again.embeddings(), np.stack([e.embedding for e in snapshot]))
        with pytest.raises(LibraryMismatchError, match="store"):
            DangerLibrary(ENCODER_ID, DIM + 1, store)


def test_store_failure_leaves_memory_unchanged(tmp_path: Path) -> None:
    store = SqliteLibraryStore(tmp_path / "lib.db", ENCODER_ID, DIM)
    lib = DangerLibrary(ENCODER_ID, DIM, store)
    lib.add(make_entries(1, seed=7)[0])
    store.close()
    with pytest.raises(ValueError, match="closed"):
        lib.add(make_entry(np.random.default_rng(8), 5))
    assert len(lib) == 1 and lib.embeddings().shape == (1, DIM)
