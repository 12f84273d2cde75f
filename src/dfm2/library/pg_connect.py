"""Connecting to a fleet database, and what libraries (namespaces) it holds."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import psycopg
from psycopg.conninfo import conninfo_to_dict
from psycopg.rows import dict_row

from dfm2.library.base import redacted_url


@dataclass(frozen=True)
class Namespace:
    """One library of a fleet database: whose experience (``embodiment``), in which
    feature space (``encoder_id``, ``embedding_dim``), and how many entries it holds."""

    embodiment: str
    encoder_id: str
    embedding_dim: int
    entries: int


def connect(url: str, timeout_s: float, **options: Any) -> psycopg.Connection[Any]:
    """An autocommit connection to ``url``; ``ValueError`` naming it if that fails."""
    shown = redacted_url(url)
    try:
        conninfo_to_dict(url)
    except psycopg.ProgrammingError as exc:
        raise ValueError(f"url: {shown} is not a PostgreSQL URL ({exc})") from None
    try:
        return psycopg.connect(
            url,
            autocommit=True,
            row_factory=dict_row,
            connect_timeout=max(2, math.ceil(timeout_s)),
            application_name="dfm2",
            **options,
        )
    except psycopg.Error as exc:
        detail = str(exc).strip().replace("\n", " ")
        raise ValueError(f"url: cannot connect to the fleet library {shown} ({detail})") from None


def list_namespaces(url: str, *, timeout_s: float = 5.0) -> list[Namespace]:
    """The libraries of the fleet database at ``url`` (empty if it holds none yet)."""
    with connect(url, timeout_s) as conn:
        found = conn.execute("SELECT to_regclass('dfm2_libraries') AS t").fetchone()
        if found is None or found["t"] is None:
            return []
        rows = conn.execute(
            "SELECT l.embodiment, l.encoder_id, l.embedding_dim, count(e.entry_id) AS n "
            "FROM dfm2_libraries l LEFT JOIN dfm2_entries e USING (library_id) "
            "GROUP BY l.library_id ORDER BY l.embodiment, l.encoder_id"
        ).fetchall()
    return [Namespace(r["embodiment"], r["encoder_id"], r["embedding_dim"], r["n"]) for r in rows]
