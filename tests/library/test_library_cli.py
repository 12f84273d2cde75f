"""``dfm2 library list|show|export|import`` through ``dfm2.cli.main``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from library_factories import DIM, ENCODER_ID, export_doc, make_entries, make_entry, stored

import dfm2.cli
from dfm2.library import JSON_SCHEMA_VERSION, SqliteLibraryStore


@pytest.fixture(autouse=True)
def _only_library_commands(monkeypatch: pytest.MonkeyPatch) -> None:
    """Run the real ``main`` with only this package's command group registered, so
    these tests do not depend on other packages' CLI modules."""
    monkeypatch.setattr(dfm2.cli, "_COMMAND_GROUPS", (("dfm2.library.cli", "register"),))


def _db_with(path: Path, n: int = 5, seed: int = 11) -> list:
    return stored(path, make_entries(n, seed=seed))


def test_export_import_round_trip_is_exact(tmp_path: Path) -> None:
    entries = _db_with(tmp_path / "a.db")
    out = tmp_path / "lib.json"
    assert dfm2.cli.main(["library", "export", "--db", str(tmp_path / "a.db"), str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["schema_version"] == JSON_SCHEMA_VERSION
    assert (data["encoder_id"], data["embedding_dim"]) == (ENCODER_ID, DIM)
    assert len(data["entries"]) == len(entries)
    new_db = tmp_path / "b.db"
    assert dfm2.cli.main(["library", "import", "--db", str(new_db), str(out)]) == 0
    with SqliteLibraryStore.open_existing(new_db) as store:
        assert (store.encoder_id, store.embedding_dim) == (ENCODER_ID, DIM)
        loaded = store.load_all()
    assert loaded == entries
    assert all(
        a.embedding.tobytes() == b.embedding.tobytes() for a, b in zip(loaded, entries, strict=True)
    )
    # importing again replaces rather than duplicates
    assert dfm2.cli.main(["library", "import", "--db", str(new_db), str(out)]) == 0
    with SqliteLibraryStore.open_existing(new_db) as store:
        assert store.load_all() == entries


def test_list_and_show_print_the_entry(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    db = tmp_path / "a.db"
    entries = _db_with(db, n=3)
    assert dfm2.cli.main(["library", "list", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    for entry in entries:
        assert entry.entry_id[:8] in out
        assert entry.description in out  # includes "[...]", which must not be eaten as markup
    assert f"{entries[0].field.length_scale_xy_m:.3g}" in out
    target = entries[1]
    assert dfm2.cli.main(["library", "show", "--db", str(db), target.entry_id[:10]]) == 0
    out = capsys.readouterr().out
    assert target.entry_id in out and target.description in out
    assert repr(target.field.noise_var) in out
    assert target.signal_kind in out


def test_show_unknown_and_ambiguous_ids(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    db = tmp_path / "a.db"
    _db_with(db, n=3)
    assert dfm2.cli.main(["library", "show", "--db", str(db), "zzz"]) == 2
    assert "no entry id starts with 'zzz'" in capsys.readouterr().err
    assert dfm2.cli.main(["library", "show", "--db", str(db), "0000"]) == 2  # all ids do
    assert "matches 3 entries" in capsys.readouterr().err


def test_import_malformed_json_names_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    bad = tmp_path / "broken.json"
    bad.write_text('{"schema_version": 1, "entries": [')
    db = tmp_path / "new.db"
    assert dfm2.cli.main(["library", "import", "--db", str(db), str(bad)]) == 2
    err = capsys.readouterr().err
    assert "broken.json" in err and "malformed JSON" in err
    assert "Traceback" not in err
    assert not db.exists()  # nothing created from a bad file


def test_import_bad_entry_names_file_and_index(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    doc = export_doc(make_entries(2, seed=1))
    del doc["entries"][1]["signal_kind"]
    src = tmp_path / "lib.json"
    src.write_text(json.dumps(doc))
    assert dfm2.cli.main(["library", "import", "--db", str(tmp_path / "x.db"), str(src)]) == 2
    err = capsys.readouterr().err
    assert "lib.json" in err and "entries[1]" in err and "signal_kind" in err


def test_import_into_mismatched_db_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    db = tmp_path / "a.db"
    original = _db_with(db, n=2)
    other = make_entry(np.random.default_rng(0), 0, dim=DIM + 4)
    doc = export_doc([other], dim=DIM + 4)
    src = tmp_path / "wide.json"
    src.write_text(json.dumps(doc))
    assert dfm2.cli.main(["library", "import", "--db", str(db), str(src)]) == 2
    err = capsys.readouterr().err
    assert "wide.json" in err and f"embedding_dim={DIM}" in err and f"{DIM + 4}" in err
    with SqliteLibraryStore.open_existing(db) as store:
        assert store.load_all() == original


def test_missing_db_is_a_clean_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert dfm2.cli.main(["library", "list", "--db", str(tmp_path / "none.db")]) == 2
    assert "none.db" in capsys.readouterr().err
    assert not (tmp_path / "none.db").exists()


def test_export_onto_the_library_itself_is_refused_and_loses_nothing(tmp_path, capsys, monkeypatch):
    db = tmp_path / "a.db"
    _db_with(db)
    before = db.read_bytes()
    (tmp_path / "link.json").symlink_to(db)
    monkeypatch.chdir(tmp_path)
    for target in (str(db), "a.db", str(tmp_path / "link.json")):
        assert dfm2.cli.main(["library", "export", "--db", str(db), target]) == 2
        assert "is the library itself" in " ".join(capsys.readouterr().err.split())
    assert db.read_bytes() == before
    with SqliteLibraryStore.open_existing(db) as store:
        assert len(store.load_all()) == 5


def test_read_only_commands_leave_every_file_as_it_was(tmp_path, capsys) -> None:
    import sqlite3

    db = tmp_path / "a.db"
    entries = _db_with(db)
    foreign = tmp_path / "foreign.db"
    with sqlite3.connect(foreign) as conn:
        conn.execute("CREATE TABLE songs (title TEXT)")
    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    before = {p: p.read_bytes() for p in (db, foreign, empty)}
    assert dfm2.cli.main(["library", "list", "--db", str(db)]) == 0
    assert dfm2.cli.main(["library", "show", entries[0].entry_id[:8], "--db", str(db)]) == 0
    assert dfm2.cli.main(["library", "export", "--db", str(db), str(tmp_path / "x.json")]) == 0
    for bad in (foreign, empty):
        assert dfm2.cli.main(["library", "list", "--db", str(bad)]) == 2
    capsys.readouterr()
    assert {p: p.read_bytes() for p in before} == before
    with sqlite3.connect(foreign) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "delete"  # not switched
    assert not any(tmp_path.glob("foreign.db-*")) and not any(tmp_path.glob("empty.db-*"))


def test_an_output_path_that_cannot_be_used_is_an_error_naming_it(tmp_path, capsys) -> None:
    db = tmp_path / "a.db"
    _db_with(db)
    (tmp_path / "folder.json").mkdir()
    cases = [
        (tmp_path / "folder.json", "Is a directory"),
        (tmp_path / "a.db" / "x.json", "Not a directory"),
    ]
    for target, why in cases:
        assert dfm2.cli.main(["library", "export", "--db", str(db), str(target)]) == 2
        err = " ".join(capsys.readouterr().err.split())
        assert (why in err or "does not exist" in err) and "Traceback" not in err, err
        assert str(target.parent) in err  # the path is named


def test_export_onto_a_sidecar_or_import_from_the_library_is_refused(tmp_path, capsys) -> None:
    db = tmp_path / "a.db"
    _db_with(db)
    (tmp_path / "sub").mkdir()
    (tmp_path / "shm-link.json").symlink_to(tmp_path / "a.db-shm")  # dangling: no -shm now
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    for target in (
        tmp_path / "a.db-wal",  # does not exist while no connection is open
        tmp_path / "shm-link.json",
        tmp_path / "sub" / ".." / "a.db",
    ):
        assert dfm2.cli.main(["library", "export", "--db", str(db), str(target)]) == 2
        assert "is the library itself" in " ".join(capsys.readouterr().err.split())
    assert dfm2.cli.main(["library", "import", "--db", str(db), str(db)]) == 2
    assert "is the library itself" in " ".join(capsys.readouterr().err.split())
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert after == before  # nothing written, no file created
    assert not (tmp_path / "a.db-wal").exists()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"comment": "hand edited"}, "unknown key 'comment'"),
        ({"schema_version": True}, "schema_version True is not supported"),
        ({"schema_version": 1.0}, "schema_version 1.0 is not supported"),
    ],
)
def test_import_refuses_unknown_top_level_keys_and_odd_versions(
    tmp_path: Path, capsys: pytest.CaptureFixture, change: dict, message: str
) -> None:
    doc = export_doc(make_entries(1, seed=2)) | change
    src = tmp_path / "lib.json"
    src.write_text(json.dumps(doc))
    db = tmp_path / "x.db"
    assert dfm2.cli.main(["library", "import", "--db", str(db), str(src)]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "lib.json" in err and message in err
    assert not db.exists()


def test_hostile_library_entries_are_listed_and_shown_literally(tmp_path, capsys) -> None:
    import dataclasses

    db = tmp_path / "a.db"
    entry = dataclasses.replace(
        make_entry(np.random.default_rng(3)),
        description="fan [/bold] \x1b[31mred",
        label="[red]x\x07",
    )
    with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
        store.upsert([entry])
    assert dfm2.cli.main(["library", "list", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    assert "[red]x\\x07: fan [/bold] \\x1b[31mred" in " ".join(out.split())
    assert dfm2.cli.main(["library", "show", "--db", str(db), entry.entry_id[:6]]) == 0
    out = capsys.readouterr().out
    assert "fan [/bold] \\x1b[31mred" in out and "\x1b" not in out and "\x07" not in out
