"""Danger-library speed on the SQLite and the PostgreSQL store, side by side
(issue 20: target top-k match <= 10 ms at 10^4 entries).

For K = 10^3, 10^4, 10^5 entries (D = 384, the simulated encoder's MiniLM space; a
fitted field and 4 cause voxels each) and each store, prints medians of

  * match       DangerLibrary.match(one query, k=5): the fast loop's lookup
  * match x64   the same for a batch of 64 queries
  * cold load   open the store and build the DangerLibrary (every row read and checked)
  * refresh     DangerLibrary.refresh() after another writer added one entry (what a
                LISTEN/NOTIFY triggers): SQLite re-reads and re-checks every row,
                PostgreSQL fetches only the rows written since (written_version)

Matching runs in NumPy over the library's cached (K, D) matrix, whichever store is
behind it: the store only decides how fast the cache is (re)loaded. The PostgreSQL
server is a throwaway local one (Unix socket, fsync off: reads do not care) unless
``--url`` names another.

Run:  .venv/bin/python benchmarks/bench_library.py [--sizes 1000,10000,100000]
      [--repeats 20] [--url postgresql://…] [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from dfm2.disturbance.base import FieldParams
from dfm2.library import DangerEntry, DangerLibrary, open_store

ENCODER_ID = "bench/minilm-384"
EMBODIMENT = "quadrotor"


def median_time_s(
    fn: Callable[[], object],
    repeats: int,
    *,
    warm_up: bool = True,
    before: Callable[[], object] | None = None,
) -> float:
    """Median wall time of ``fn`` over ``repeats`` calls (after one warm-up call unless
    ``warm_up`` is False); ``before()`` runs untimed before each call."""
    if warm_up:
        fn()
    times = []
    for _ in range(repeats):
        if before is not None:
            before()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def make_entries(n: int, dim: int, rng: np.random.Generator) -> list[DangerEntry]:
    """``n`` entries with unit embeddings, a fitted two-weight field and 4 voxels."""
    field = FieldParams(
        length_scale_xy_m=1.3,
        length_scale_z_m=0.7,
        weight_mean=(0.41, 0.02),
        weight_cov=((0.01, 0.0), (0.0, 0.01)),
        noise_var=0.004,
        n_samples=60,
        gram=((4.1, 0.3), (0.3, 60.0)),
        moment=(1.7, 1.2),
        sum_sq=0.9,
        config={"max_voxels": 64},
    )
    emb = rng.normal(size=(n, dim)).astype(np.float32)
    emb /= np.linalg.norm(emb, axis=1, keepdims=True)
    kinds = ("tracking_error", "cov_trace")
    return [
        DangerEntry(
            entry_id=f"e{i:07d}",
            description=f"hazard {i}",
            embedding=emb[i],
            encoder_id=ENCODER_ID,
            signal_kind=kinds[i % 2],
            field=field,
            cause_centers_m=rng.normal(size=(4, 3)),
            created_at_s=1.7e9 + i,
            metadata={"fit_mode": "new"},
        )
        for i in range(n)
    ]


@contextmanager
def postgres_url(url: str | None) -> Iterator[Callable[[], str]]:
    """A maker of fresh, empty databases: on ``url``'s server (``url`` itself, so one
    size at a time) or on a throwaway local server."""
    if url is not None:
        yield lambda: url
        return
    from dfm2.library.pg_local import LocalPostgres

    names = iter(range(1000))
    with LocalPostgres() as server:
        yield lambda: server.create_database(f"bench_{next(names)}")


def bench_store(
    location: str, entries: list[DangerEntry], queries: np.ndarray, repeats: int
) -> dict[str, float]:
    """Fill the store at ``location`` with ``entries``; medians [ms] of match, match x64,
    cold load and refresh."""
    dim = queries.shape[1]
    t0 = time.perf_counter()
    with open_store(location, ENCODER_ID, dim, embodiment=EMBODIMENT) as store:
        store.upsert(entries)
    fill_s = time.perf_counter() - t0
    slow = 3 if len(entries) >= 50_000 else max(5, repeats // 4)

    def cold() -> DangerLibrary:
        store = open_store(location, ENCODER_ID, dim, embodiment=EMBODIMENT)
        library = DangerLibrary(ENCODER_ID, dim, store)
        library.close()
        return library

    load_s = median_time_s(cold, slow, warm_up=False)
    store = open_store(location, ENCODER_ID, dim, embodiment=EMBODIMENT)
    library = DangerLibrary(ENCODER_ID, dim, store)
    assert len(library) == len(entries)
    one, batch = queries[0], queries[:64]
    match_s = median_time_s(lambda: library.match(one, k=5), repeats)
    batch_s = median_time_s(lambda: library.match(batch, k=5), repeats)
    mate = open_store(location, ENCODER_ID, dim, embodiment=EMBODIMENT)
    news = iter(make_entries(slow, dim, np.random.default_rng(-len(entries) % 2**32)))
    renamed = (dataclasses.replace(e, entry_id=f"mate-{e.entry_id}") for e in news)
    refresh_s = median_time_s(
        library.refresh, slow, warm_up=False, before=lambda: mate.upsert([next(renamed)])
    )
    assert len(library) == len(entries) + slow
    mate.close()
    library.close()
    return {
        "fill_s": fill_s,
        "match_ms": 1e3 * match_s,
        "match64_ms": 1e3 * batch_s,
        "cold_load_ms": 1e3 * load_s,
        "refresh_ms": 1e3 * refresh_s,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="1000,10000,100000", help="library sizes K, comma-separated")
    p.add_argument("--dim", type=int, default=384, help="embedding length D")
    p.add_argument("--repeats", type=int, default=20, help="timed calls per match median")
    p.add_argument("--url", default=None, help="PostgreSQL server database (default: throwaway)")
    p.add_argument("--json", action="store_true", help="print the numbers as JSON")
    args = p.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    rng = np.random.default_rng(0)
    queries = rng.normal(size=(64, args.dim)).astype(np.float32)
    rows: list[dict[str, float | int | str]] = []
    with tempfile.TemporaryDirectory() as tmp, postgres_url(args.url) as new_database:
        for k in sizes:
            entries = make_entries(k, args.dim, np.random.default_rng(k))
            for name, location in (
                ("sqlite", str(Path(tmp) / f"lib-{k}.db")),
                ("postgresql", new_database()),
            ):
                rows.append(
                    {
                        "store": name,
                        "entries": k,
                        **bench_store(location, entries, queries, args.repeats),
                    }
                )
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    table = Table(title=f"danger library, D={args.dim}, medians (target: match <= 10 ms at 10^4)")
    for col in (
        "entries",
        "store",
        "match [ms]",
        "match x64 [ms]",
        "cold load [ms]",
        "refresh [ms]",
        "fill [s]",
    ):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(
            f"{r['entries']:,}",
            str(r["store"]),
            f"{r['match_ms']:.2f}",
            f"{r['match64_ms']:.2f}",
            f"{r['cold_load_ms']:.0f}",
            f"{r['refresh_ms']:.0f}",
            f"{r['fill_s']:.1f}",
        )
    Console().print(table)


if __name__ == "__main__":
    main()
