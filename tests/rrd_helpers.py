"""Reading a rerun recording back with rerun's own reader (``rerun.chunk.RrdReader``),
for the tests of ``--rerun``."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

_SKIP = ("rerun.controls.RowId", "log_time")


def read_rrd(path: Path) -> dict[str, list[dict[str, Any]]]:
    """Every row of the recording at ``path``: entity path → its rows, static rows
    first, then in ``sim_time`` order; a row is {column: value}, ``sim_time`` in
    seconds and each component as the list of its instances (e.g.
    ``row["Scalars:scalars"] == [0.05]``)."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n not in _SKIP]
        cols = {}
        for n in names:
            col = batch.column(n)
            if n == "sim_time":  # nanoseconds as a duration: exact in int64
                cols[n] = [None if v is None else v / 1e9 for v in col.cast(pa.int64()).to_pylist()]
            else:
                cols[n] = col.to_pylist()
        for i in range(batch.num_rows):
            rows[chunk.entity_path].append({n: cols[n][i] for n in names})
    for entity_rows in rows.values():
        entity_rows.sort(key=lambda r: -math.inf if r.get("sim_time") is None else r["sim_time"])
    return dict(rows)


def values(rows: list[dict[str, Any]], column: str) -> list[Any]:
    """``column`` of the rows that have it (not None)."""
    return [r[column] for r in rows if r.get(column) is not None]
