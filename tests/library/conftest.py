"""A throwaway PostgreSQL server for the fleet-library tests: one cluster per test
session (``initdb`` + ``pg_ctl`` on a temporary directory, Unix socket, trust auth),
one fresh database per test.

Without the server binaries (or psycopg) the tests that need them are skipped,
saying why — except under ``CI=1`` (set by ``.ci/run``), where they fail: CI must run them.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import pytest
from pg_helpers import need_psycopg, unavailable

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


@pytest.fixture
def pg_url_factory(pg_server: object):
    """Makes further new databases (``factory() -> url``)."""
    return lambda: pg_server.create_database(f"test_{next(_NAMES)}")  # type: ignore[attr-defined]
