"""Fuzzing the ``dfm2`` command line: argument vectors generated from the real parser
(every command, every option, so a new one is covered) with odd values and odd files.
Only the documented outcomes may come out: exit code 0, a usage error (argparse's
exit 2) or exit code 2 with one ``dfm2 COMMAND: error: …`` line on stderr; never a
traceback, another exception, a raw control character on the terminal, or a wait.

Every vector of a command that writes a run folder carries ``--out`` naming a file,
which each such command must refuse before any work, so nothing here flies a
mission, builds a dataset or fits a field; the rest (scenario, library) are quick.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import os
import shutil
import signal
import tempfile
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import dfm2.cli
from dfm2.cli import build_parser

ODD_TEXT = (
    "-1",
    "0",
    "1",
    "2",
    "3",
    "1e8",
    "100000000",
    "99999999999999999999999",
    "nan",
    "-inf",
    "0x10",
    "",
    " ",
    "fan [/bold] \x1b[31mred",
    "a,b,,",
    "droan-gl",
    "dfm2",
    "16x16",
    "99999x1",
    "test",
    "offline",
)
FILES = (
    "missing.toml",
    "folder",
    "empty.txt",
    "binary.bin",
    "scenario.toml",
    "hostile [b].toml",
    "broken.toml",
    "deep.toml",
    "lib.db",
    "garbage.db",
    "lib.json",
    "deep.json",
    "afile/below",
)


def _leaf_parsers(parser: argparse.ArgumentParser, prefix=()):
    """(argv prefix, parser) of every runnable command (``("library", "list")`` …)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield prefix, parser
        return
    for name, sub in subs[0].choices.items():
        yield from _leaf_parsers(sub, (*prefix, name))


COMMANDS = dict(_leaf_parsers(build_parser()))


NUMBERS = (
    "-1",
    "0",
    "1",
    "2",
    "3",
    "0.5",
    "1e8",
    "100000000",
    "99999999999999999999999",
    "nan",
    "-inf",
)


def _value(action: argparse.Action) -> st.SearchStrategy[str]:
    """An option's value: mostly of its kind (a choice, a number, a file), else odd."""
    if action.choices:
        fitting: tuple[str, ...] = tuple(str(c) for c in action.choices)
    elif action.type in (int, float):
        fitting = NUMBERS
    elif action.type is Path:
        fitting = FILES
    else:
        fitting = ODD_TEXT + FILES
    return st.one_of(st.sampled_from(fitting), st.sampled_from(ODD_TEXT + FILES))


@st.composite
def argument_vectors(draw) -> list[str]:
    """A command, its positionals and a few of its options with odd values."""
    prefix = draw(st.sampled_from(sorted(COMMANDS)))
    parser = COMMANDS[prefix]
    argv = list(prefix)
    optional = []
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        if not action.option_strings:  # a positional
            argv.append(draw(_value(action)))
        elif action.option_strings != ["--out"]:
            optional.append(action)
    chosen = draw(st.lists(st.sampled_from(optional), max_size=4, unique_by=id)) if optional else []
    for action in chosen:
        argv.append(action.option_strings[-1])
        if action.nargs != 0:
            argv.append(draw(_value(action)))
    if any(a.option_strings == ["--out"] for a in parser._actions):
        argv += ["--out", "afile"]  # a file: the run folder is refused before any work
    return argv


def _make_files(root: Path) -> None:
    """The FILES of the pool in ``root``."""
    from dfm2.eval.warehouse.demo import demo_scenario_path
    from dfm2.library import SqliteLibraryStore, write_library_json
    from dfm2.sim.drone.scenario_io import load_scenario, save_scenario

    (root / "folder").mkdir()
    (root / "empty.txt").write_text("")
    (root / "binary.bin").write_bytes(bytes(range(256)))
    (root / "afile").write_text("a file, not a folder")
    scenario = load_scenario(demo_scenario_path())
    save_scenario(scenario, root / "scenario.toml")
    save_scenario(dataclasses.replace(scenario, name="fan [/bold] \x1b[31m"), root / FILES[5])
    (root / "broken.toml").write_text('name = "x"\n[world\n')
    (root / "deep.toml").write_text("name = " + "[" * 5000 + "]" * 5000)
    (root / "garbage.db").write_bytes(b"SQLite format 3\x00" + bytes(200))
    (root / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    with SqliteLibraryStore(root / "lib.db", "enc", 4) as store:
        assert store.load_all() == []
    write_library_json(root / "lib.json", "enc", 4, [])


class _TooSlow(BaseException):
    """Raised by SIGALRM into a command that runs past its limit (a BaseException, so
    no ``except Exception`` or the CLI's error path can swallow it)."""


@contextlib.contextmanager
def _time_limit(seconds: int):
    def alarm(signum, frame):
        raise _TooSlow(f"still running after {seconds} s: checks must come before the work")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@pytest.fixture(scope="module")
def pool(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The FILES, made once (copied for every vector: commands write); every command's
    module imported outside the timed examples."""
    build_parser()
    root = tmp_path_factory.mktemp("pool")
    _make_files(root)
    return root


@settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(argument_vectors())
def test_every_command_gives_only_the_documented_outcomes(pool, argv) -> None:
    here = os.getcwd()
    with tempfile.TemporaryDirectory() as parent:
        tmp = Path(parent) / "w"
        shutil.copytree(pool, tmp)
        out, err = io.StringIO(), io.StringIO()
        os.chdir(tmp)
        t0 = time.perf_counter()
        try:
            with _time_limit(20), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    rc = dfm2.cli.main(argv)
                except SystemExit as exc:  # argparse: a malformed option
                    assert exc.code == 2, exc.code
                    rc = "usage"
        finally:
            os.chdir(here)
        elapsed = time.perf_counter() - t0
        afile_kept = (Path(tmp) / "afile").read_text() == "a file, not a folder"
    event(f"{argv[0]}: {rc}")
    stderr = err.getvalue()
    if rc == "usage":
        assert "error:" in stderr and "usage:" in stderr
    elif rc == 2:
        lines = stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"dfm2 {argv[0]}: error: "), stderr
    else:
        assert rc == 0, rc
    assert "\x1b" not in out.getvalue() + stderr
    assert afile_kept
    assert elapsed < 10.0, f"{argv} ran {elapsed:.1f} s: checks must come before the work"


def test_the_vectors_reach_every_command() -> None:
    assert {p[0] for p in COMMANDS} >= {
        "demo",
        "characterise",
        "library",
        "scenario",
        "attribution",
        "bench",
        "replay",
    }
    assert ("library", "import") in COMMANDS and ("scenario", "show") in COMMANDS
