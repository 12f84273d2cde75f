"""What the fleet-library tests share: skip (or under CI=1 fail) without PostgreSQL."""

from __future__ import annotations

import os
from types import ModuleType

import pytest


def unavailable(reason: str) -> None:
    """Skip the calling test (module, at import) saying why; under ``CI=1`` fail instead."""
    if os.environ.get("CI", "") not in ("", "0"):
        pytest.fail(f"CI=1 and the PostgreSQL tests cannot run: {reason}", pytrace=False)
    pytest.skip(reason, allow_module_level=True)


def need_psycopg() -> ModuleType:
    """The ``psycopg`` module, or the test module is skipped (CI: fails)."""
    try:
        import psycopg
    except ImportError:
        unavailable("psycopg is not installed (pip install 'dfm2[fleet]')")
    return psycopg


def sql(url: str, query: str, params: tuple = ()) -> list[tuple]:
    """Run one statement on database ``url`` in its own connection; its rows."""
    with need_psycopg().connect(url, autocommit=True) as conn:
        cur = conn.execute(query, params)
        return cur.fetchall() if cur.description else []
