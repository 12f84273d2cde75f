"""Crash safety: a writer SIGKILLed in the middle of a transaction loses nothing committed."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from library_factories import ENCODER_ID, make_entries

from dfm2.library import DangerLibrary, SqliteLibraryStore

N_COMMITTED = 20
N_BEFORE_KILL = 1500  # rows inserted in the doomed transaction before the kill
N_DOOMED = 3000
DIM = 512  # 2 KiB per embedding: the doomed rows overflow SQLite's page cache into the WAL

CHILD = """
import os, signal, sys
sys.path.insert(0, {helper_dir!r})
import library_factories as lf
import dfm2.library.sqlite_store as ss

store = ss.SqliteLibraryStore({db!r}, lf.ENCODER_ID, {dim})
store.upsert(lf.make_entries({n_committed}, seed=1, dim={dim}))
print("committed", len(store.load_all()), flush=True)

real_entry_to_row = ss.entry_to_row
written = 0

def entry_to_row_then_die(entry):
    global written
    if written == {n_before_kill}:
        conn = store._conn
        count = conn.execute("SELECT count(*) FROM entries").fetchone()[0]
        print("uncommitted view", count, "in_transaction", conn.in_transaction, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    written += 1
    return real_entry_to_row(entry)

ss.entry_to_row = entry_to_row_then_die
store.upsert(lf.make_entries({n_doomed}, seed=2, dim={dim}))
print("UNREACHABLE: the transaction committed", flush=True)
"""


@pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL is POSIX-only")
def test_sigkill_mid_transaction_keeps_exactly_the_committed_entries(tmp_path: Path) -> None:
    db = tmp_path / "lib.db"
    script = textwrap.dedent(CHILD).format(
        helper_dir=str(Path(__file__).parent),
        db=str(db),
        dim=DIM,
        n_committed=N_COMMITTED,
        n_before_kill=N_BEFORE_KILL,
        n_doomed=N_DOOMED,
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert f"committed {N_COMMITTED}" in proc.stdout
    # the child really died inside an open transaction holding the extra rows
    assert f"uncommitted view {N_COMMITTED + N_BEFORE_KILL} in_transaction True" in proc.stdout, (
        proc.stdout
    )
    assert "UNREACHABLE" not in proc.stdout
    # ... and some of those uncommitted pages had already spilled into the WAL file
    assert (tmp_path / "lib.db-wal").stat().st_size > 1_000_000

    expected = make_entries(N_COMMITTED, seed=1, dim=DIM)
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        assert store.load_all() == expected
        # the recovered file takes new writes as usual
        extra = make_entries(3, seed=3, dim=DIM)
        store.upsert(extra)
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        library = DangerLibrary(ENCODER_ID, DIM, store)
        assert list(library) == expected + extra
