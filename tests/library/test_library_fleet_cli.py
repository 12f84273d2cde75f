"""``dfm2 library … --db postgresql://…`` and ``dfm2 library sync`` through ``dfm2.cli.main``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from library_factories import DIM, ENCODER_ID, export_doc, make_entries

from pg_helpers import need_psycopg

need_psycopg()

import dfm2.cli  # noqa: E402
from dfm2.library import SqliteLibraryStore  # noqa: E402
from dfm2.library.pg_store import PostgresLibraryStore  # noqa: E402


@pytest.fixture(autouse=True)
def _only_library_commands(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(dfm2.cli, "_COMMAND_GROUPS", (("dfm2.library.cli", "register"),))


def _library(*args: str) -> int:
    return dfm2.cli.main(["library", *args])


def _said(capsys: pytest.CaptureFixture, stream: str = "out") -> str:
    """What the command printed, its line wrapping undone."""
    return " ".join(getattr(capsys.readouterr(), stream).split())


def test_import_list_show_export_on_a_fleet_database(
    pg_url: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    entries = make_entries(3, seed=4)
    doc = tmp_path / "in.json"
    doc.write_text(json.dumps(export_doc(entries)))
    assert _library("import", "--db", pg_url, str(doc)) == 2  # which namespace?
    assert "--embodiment" in _said(capsys, "err")
    assert _library("import", "--db", pg_url, "--embodiment", "quadrotor", str(doc)) == 0
    assert "3 new, 0 replaced" in _said(capsys)
    assert _library("list", "--db", pg_url) == 0
    out = _said(capsys)
    assert "3 entries" in out and "embodiment=quadrotor" in out
    assert all(e.entry_id[:8] in out for e in entries)
    assert _library("show", "--db", pg_url, entries[1].entry_id[:10]) == 0
    assert entries[1].description in _said(capsys)
    out_json = tmp_path / "out.json"
    assert _library("export", "--db", pg_url, str(out_json)) == 0
    assert json.loads(out_json.read_text()) == json.loads(doc.read_text())


def test_sync_command_two_robots_and_a_new_one(
    pg_url: str, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    a, b, new = tmp_path / "a.db", tmp_path / "b.db", tmp_path / "new.db"
    mine, theirs = make_entries(2, seed=5), make_entries(3, seed=6)
    for path, entries in ((a, mine), (b, theirs)):
        with SqliteLibraryStore(path, ENCODER_ID, DIM) as store:
            store.upsert(entries)
    assert _library("sync", "--db", str(a), "--fleet", pg_url) == 2
    assert "--embodiment: " in _said(capsys, "err")  # the file names no embodiment yet
    assert _library("sync", "--db", str(a), "--fleet", pg_url, "--embodiment", "quadrotor") == 0
    assert "2 new to the fleet" in _said(capsys)
    assert _library("sync", "--db", str(b), "--fleet", pg_url, "--embodiment", "quadrotor") == 0
    assert "3 new to the fleet, 2 new to the robot" in _said(capsys)
    assert _library("sync", "--db", str(new), "--fleet", pg_url) == 0  # a robot with no file
    assert "both hold 5 entries" in _said(capsys)
    with SqliteLibraryStore.open_existing(new) as store:
        assert {e.entry_id for e in store.load_all()} == {e.entry_id for e in mine + theirs}
        assert store.embodiment == "quadrotor"
    assert _library("sync", "--db", pg_url, "--fleet", pg_url) == 2
    assert "--db: the robot's library is a SQLite file" in _said(capsys, "err")
    with PostgresLibraryStore(pg_url, ENCODER_ID, DIM, embodiment="quadrotor") as fleet:
        assert len(fleet.load_all()) == 5
