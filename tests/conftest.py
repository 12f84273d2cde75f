"""Shared test helpers at the top of tests/ (truth_helpers.py, pg_helpers.py) are
importable from every test folder.

The fleet-library tests get a throwaway PostgreSQL server: one cluster per test
session (``initdb`` + ``pg_ctl`` on a temporary directory, Unix socket, trust auth),
started only when a test asks for it, and one fresh database per test (``pg_url``).
Without the server binaries (or psycopg) those tests are skipped, saying why —
except under ``CI=1`` (set by ``.ci/run``), where they fail: CI must run them.
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from pg_helpers import need_psycopg, unavailable  # noqa: E402

_NAMES = itertools.count()


@pytest.fixture(scope="session")
def pg_server() -> Iterator[object]:
    """The session's running :class:`~dfm2.library.pg_local.LocalPostgres`."""
    need_psycopg()
    from dfm2.library.pg_local import LocalPostgres, find_server_binaries

    if find_server_binaries() is None:
        unavailable(
            "PostgreSQL server binaries (initdb, pg_ctl) not found; install them "
            "(Debian/Ubuntu: apt-get install postgresql) to run the fleet-library tests"
        )
    server = LocalPostgres().start()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture
def pg_url(pg_server: object) -> str:
    """The URL of a new, empty database on the session's server."""
    return pg_server.create_database(f"test_{next(_NAMES)}")  # type: ignore[attr-defined]
