"""Deterministic danger-entry factories shared by the library tests (and the crash child)."""

from __future__ import annotations

import dataclasses
import multiprocessing
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from dfm2.disturbance.base import FieldParams
from dfm2.library import (
    JSON_SCHEMA_VERSION,
    DangerEntry,
    DangerLibrary,
    LibraryStore,
    SqliteLibraryStore,
)

ENCODER_ID = "test-encoder/v1"
DIM = 16


def make_field(rng: np.random.Generator, n_samples: int = 50) -> FieldParams:
    """A FieldParams with awkward (non-round) floats so bit-exactness is really tested."""
    a, b, c = rng.normal(size=3)
    return FieldParams(
        length_scale_xy_m=float(rng.uniform(0.3, 3.0)),
        length_scale_z_m=float(rng.uniform(0.2, 1.5)),
        weight_mean=(float(rng.normal()), float(rng.normal())),
        weight_cov=((float(abs(a)) + 0.1, float(c) * 0.01), (float(c) * 0.01, float(abs(b)) + 0.1)),
        noise_var=float(rng.uniform(1e-4, 1e-2)),
        n_samples=n_samples,
        gram=((float(rng.uniform(1, 9)), 0.5), (0.5, float(rng.uniform(1, 9)))),
        moment=(float(rng.normal()), float(rng.normal())),
        sum_sq=float(rng.uniform(0, 10)),
        config={"max_voxels": 64, "prior_var": 1.0},
    )


def make_entry(
    rng: np.random.Generator,
    index: int = 0,
    *,
    dim: int = DIM,
    encoder_id: str = ENCODER_ID,
    signal_kind: str = "tracking_error",
    embedding: np.ndarray | None = None,
    n_voxels: int | None = None,
    fitted: bool = True,
    n_samples: int = 50,
) -> DangerEntry:
    """One fully populated entry; id and times come from ``rng`` and ``index`` only."""
    n_vox = int(rng.integers(0, 6)) if n_voxels is None else n_voxels
    emb = rng.normal(size=dim) if embedding is None else embedding
    created = 1.7e9 + float(rng.uniform(0, 1e6))
    return DangerEntry(
        entry_id=f"{index:06d}{rng.integers(0, 2**40):012x}",
        description=f"hazard {index} [industrial floor fan]",
        embedding=emb,
        encoder_id=encoder_id,
        signal_kind=signal_kind,
        field=make_field(rng, n_samples) if fitted else None,
        cause_centers_m=rng.normal(scale=5.0, size=(n_vox, 3)),
        created_at_s=created,
        updated_at_s=created + float(rng.uniform(0, 100)),
        encounter_count=int(rng.integers(1, 5)),
        label=None if index % 3 == 0 else f"class-{index % 3}",
        metadata={"scenario": "warehouse", "seed": index, "score": 0.1 * index},
    )


def make_entries(n: int, seed: int, *, dim: int = DIM) -> list[DangerEntry]:
    """``n`` entries, identical for the same (n, seed, dim)."""
    rng = np.random.default_rng(seed)
    return [make_entry(rng, i, dim=dim) for i in range(n)]


def stored(path: Path, entries: list[DangerEntry]) -> list[DangerEntry]:
    """Write ``entries`` into a new library file at ``path``; returns them."""
    with SqliteLibraryStore(path, ENCODER_ID, DIM) as store:
        store.upsert(entries)
    return entries


def export_doc(entries: list[DangerEntry], dim: int = DIM) -> dict:
    """A library JSON export (as ``dfm2 library export`` writes it) of ``entries``."""
    return {
        "schema_version": JSON_SCHEMA_VERSION,
        "encoder_id": ENCODER_ID,
        "embedding_dim": dim,
        "entries": [e.to_dict() for e in entries],
    }


# -- several writers merging into one entry (SQLite and PostgreSQL writer tests) -------------

BASE_ID = "base-fan"


def base_fan() -> DangerEntry:
    """The entry every writer merges into (no field yet, so the first merge brings one)."""
    entry = make_entry(np.random.default_rng(0), 0, fitted=False, n_voxels=2)
    return dataclasses.replace(entry, entry_id=BASE_ID, encounter_count=1)


def near_duplicates(writer: int, base: DangerEntry, n: int) -> list[DangerEntry]:
    """Writer ``writer``'s ``n`` near-duplicates of ``base`` (cosine ~ 0.99), each with
    a field of a different sample count (distinct across writers: 1 + 1000·writer + k)."""
    rng = np.random.default_rng(100 + writer)
    return [
        make_entry(
            rng,
            k,
            embedding=base.embedding + 0.02 * rng.normal(size=DIM),
            n_samples=1 + 1000 * writer + int(rng.integers(0, 1000)),
        )
        for k in range(n)
    ]


def merge_all(library: DangerLibrary, writer: int, n: int) -> None:
    """Writer ``writer``'s ``n`` merges into the base entry; each must merge."""
    base = library.get(BASE_ID)
    for entry in near_duplicates(writer, base, n):
        if library.add_or_merge(entry, merge_similarity=0.9).entry_id != BASE_ID:
            raise AssertionError(f"writer {writer}: {entry.entry_id} did not merge")


def run_writers(target: Callable[[str, int], None], where: str, n_writers: int) -> None:
    """Run ``target(where, writer)`` in ``n_writers`` spawned processes at once; all must
    exit cleanly."""
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=target, args=(where, w)) for w in range(n_writers)]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join(timeout=300)
    assert [proc.exitcode for proc in procs] == [0] * n_writers


def _without_time(entry: DangerEntry) -> dict:
    data = entry.to_dict()
    del data["updated_at_s"]  # wall clock of the last merge
    return data


def assert_same_as_sequential(got: DangerEntry, n_writers: int, n: int) -> None:
    """``got`` (the base entry after the writers' merges) is what the same merges, one
    after the other in one in-memory library, give: count, field, centres, description."""
    base = base_fan()
    sequential = DangerLibrary(ENCODER_ID, DIM)
    sequential.add(base)
    for writer in range(n_writers):
        for entry in near_duplicates(writer, base, n):
            sequential.add_or_merge(entry, merge_similarity=0.9)
    want = sequential.get(BASE_ID)
    assert want.encounter_count == 1 + n_writers * n
    assert got.field is not None and got.field.n_samples == max(
        e.field.n_samples for w in range(n_writers) for e in near_duplicates(w, base, n)
    )
    assert _without_time(got) == _without_time(want)


def check_others_committed(one: LibraryStore, two: LibraryStore) -> None:
    """Two stores on one empty library (two connections): a transaction of ``one`` says
    whether ``two`` committed since ``one`` last read or wrote, and one that raises
    leaves nothing behind. Closes both."""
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
        tx.upsert(make_entries(3, seed=9))
        raise RuntimeError("boom")
    assert len(two.load_all()) == 3  # all of it rolled back
    one.close()
    two.close()
