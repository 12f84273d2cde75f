"""Fuzzing danger-library JSON imports: a valid export spoiled by generated edits
(fuzz_mutations.py) is either read into entries that store and export again
unchanged, or refused with a ValueError naming the file; through ``dfm2 library
import`` it is exit code 0 or one error line with exit code 2, and a refused import
leaves the library as it was."""

from __future__ import annotations

import contextlib
import io
import json
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from library_factories import DIM, ENCODER_ID, make_entries

import dfm2.cli
from dfm2.library import SqliteLibraryStore, read_library_json
from dfm2.library.json_io import library_to_json_dict
from fuzz_mutations import apply, apply_text, mutations, text_mutations

FUZZ = settings(
    max_examples=120,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
VALID = library_to_json_dict(ENCODER_ID, DIM, make_entries(2, seed=5))


def _read(text: str, folder: Path):
    """``read_library_json`` of ``text`` written to folder/lib.json: the dump, or None
    after checking that the refusal is a ValueError naming the file."""
    path = folder / "lib.json"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        dump = read_library_json(path)
    except ValueError as exc:
        assert str(path) in str(exc), str(exc)
        event("refused")
        return None
    event("read")
    return dump


def _by_id(entries) -> dict[str, str]:
    return {e.entry_id: json.dumps(e.to_dict(), sort_keys=True) for e in entries}


@FUZZ
@given(st.lists(mutations(VALID), min_size=1, max_size=3))
def test_spoiled_exports_are_read_or_refused_by_name(edits) -> None:
    text = json.dumps(apply(VALID, edits))  # NaN and inf as JSON's NaN / Infinity
    with tempfile.TemporaryDirectory() as tmp:
        dump = _read(text, Path(tmp))
        if dump is None:
            return
        # what was accepted is finite, stores and comes back exactly
        for e in dump.entries:
            assert np.all(np.isfinite(e.embedding)) and np.all(np.isfinite(e.cause_centers_m))
        with SqliteLibraryStore(Path(tmp) / "lib.db", dump.encoder_id, dump.embedding_dim) as s:
            s.upsert(dump.entries)
            stored = s.load_all()
        assert _by_id(stored) == _by_id(dump.entries)


@FUZZ
@given(text_mutations())
def test_spoiled_export_text_is_read_or_refused_by_name(edit) -> None:
    text = apply_text(json.dumps(VALID, indent=1), edit, syntax="json")
    with tempfile.TemporaryDirectory() as tmp:
        _read(text, Path(tmp))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.lists(mutations(VALID), min_size=1, max_size=2))
def test_library_import_is_exit_0_or_one_error_line_and_a_refusal_changes_nothing(
    edits,
) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        db, src = Path(tmp) / "lib.db", Path(tmp) / "in.json"
        with SqliteLibraryStore(db, ENCODER_ID, DIM) as store:
            store.upsert(make_entries(1, seed=9))
        before = db.read_bytes()
        src.write_text(json.dumps(apply(VALID, edits)))
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = dfm2.cli.main(["library", "import", "--db", str(db), str(src)])
        if rc == 2:
            text = err.getvalue()
            assert text.startswith("dfm2 library: error: ") and text.count("\n") == 1, text
            assert db.read_bytes() == before
        else:
            assert rc == 0 and err.getvalue() == ""
