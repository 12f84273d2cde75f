"""Deterministic danger-entry factories shared by the library tests (and the crash child)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dfm2.disturbance.base import FieldParams
from dfm2.library import JSON_SCHEMA_VERSION, DangerEntry, SqliteLibraryStore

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
