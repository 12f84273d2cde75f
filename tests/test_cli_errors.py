"""The one error path of every ``dfm2`` command (``dfm2.cli.main``): bad input and
unusable paths are one line naming the path and the reason, exit code 2, no
traceback, nothing already written lost; outputs and sizes are checked before any
work; a bug keeps its traceback."""

from __future__ import annotations

import errno
import os
import stat
import time

import pytest

import dfm2._files
import dfm2.cli
from dfm2._files import check_output_dir, naming, write_text_atomic
from dfm2.cli import error_line, main


def _one_error_line(capsys: pytest.CaptureFixture, command: str) -> str:
    """stderr, checked to be exactly one ``dfm2 COMMAND: error: …`` line; its text."""
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.endswith("\n"), repr(err)
    assert err.startswith(f"dfm2 {command}: error: ") and "Traceback" not in err, err
    return err.removeprefix(f"dfm2 {command}: error: ").rstrip("\n")


# ------------------------------------------------------------------ the error line
def test_an_os_error_is_its_path_and_its_reason() -> None:
    assert error_line(PermissionError(errno.EACCES, "Permission denied", "/srv/a.toml")) == (
        "/srv/a.toml: Permission denied"
    )
    moved = OSError(errno.EXDEV, "Invalid cross-device link", "a.tmp", None, "b.json")
    assert error_line(moved) == "a.tmp -> b.json: Invalid cross-device link"
    assert error_line(OSError(errno.ENOSPC, "No space left on device")) == (
        "No space left on device"
    )
    assert error_line(FileNotFoundError("experience: x.json not found")) == (
        "experience: x.json not found"
    )


def test_the_error_line_escapes_controls_and_newlines_and_reads_no_markup() -> None:
    line = error_line(ValueError("name [/bold] \x1b[31mred\nsecond line"))
    assert line == "name [/bold] \\x1b[31mred\\nsecond line"


def test_a_write_error_naming_no_file_is_given_the_path() -> None:
    with pytest.raises(OSError, match="No space left") as info, naming("out/results.json"):
        raise OSError(errno.ENOSPC, "No space left on device")
    assert (info.value.errno, info.value.filename) == (errno.ENOSPC, "out/results.json")
    with pytest.raises(FileNotFoundError) as kept, naming("elsewhere"):
        raise FileNotFoundError(errno.ENOENT, "No such file or directory", "real/path")
    assert kept.value.filename == "real/path"  # an error that names its file keeps it


def test_a_long_message_stays_on_one_line(capsys, monkeypatch) -> None:
    def refuse(args) -> int:
        raise ValueError("x" * 300 + " [red]not markup[/red]")

    monkeypatch.setattr("dfm2.sim.cli._cmd_validate", refuse)
    parser_args = ["scenario", "validate", "any.toml"]
    monkeypatch.setattr(dfm2.cli, "_COMMAND_GROUPS", (("dfm2.sim.cli", "register"),))
    assert main(parser_args) == 2
    assert _one_error_line(capsys, "scenario") == "x" * 300 + " [red]not markup[/red]"


def test_permission_denied_names_the_path(capsys, monkeypatch) -> None:
    def denied(path):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))

    monkeypatch.setattr("dfm2.sim.cli.load_scenario", denied)
    assert main(["scenario", "validate", "/srv/locked.toml"]) == 2
    assert _one_error_line(capsys, "scenario") == "/srv/locked.toml: Permission denied"


def test_an_unexpected_error_keeps_its_traceback(monkeypatch) -> None:
    def bug(args) -> int:
        raise KeyError("a bug, not bad input")

    monkeypatch.setattr("dfm2.sim.cli._cmd_validate", bug)
    with pytest.raises(KeyError, match="a bug"):
        main(["scenario", "validate", "any.toml"])


# ----------------------------------------------------------- real paths, real errors
def test_a_directory_or_a_missing_file_as_input(tmp_path, capsys) -> None:
    assert main(["scenario", "validate", str(tmp_path)]) == 2
    assert _one_error_line(capsys, "scenario") == f"{tmp_path}: cannot read (Is a directory)"
    missing = tmp_path / "nope.toml"
    assert main(["scenario", "validate", str(missing)]) == 2
    assert "nope.toml: cannot read (No such file or directory)" in _one_error_line(
        capsys, "scenario"
    )
    assert main(["bench", "--config", str(missing)]) == 2
    assert f"{missing}: cannot read" in _one_error_line(capsys, "bench")


def test_a_full_disk_names_the_file_and_keeps_the_old_one(tmp_path, capsys, monkeypatch) -> None:
    target = tmp_path / "w.toml"
    target.write_text("old contents\n")

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(dfm2._files.os, "fsync", full)
    assert main(["scenario", "generate", "-o", str(target)]) == 2
    assert _one_error_line(capsys, "scenario") == (
        f"{target}: cannot write (No space left on device)"
    )
    assert target.read_text() == "old contents\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.toml"]  # no temporary left


def test_the_atomic_writer_never_replaces_a_device_pipe_or_directory(tmp_path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(OSError, match="exists and is not a regular file") as info:
        write_text_atomic(fifo, "x")
    assert info.value.filename == str(fifo) and stat.S_ISFIFO(fifo.stat().st_mode)
    with pytest.raises(IsADirectoryError):
        write_text_atomic(tmp_path, "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe"]


def test_the_atomic_writer_writes_through_a_link_and_keeps_permissions(tmp_path) -> None:
    real = tmp_path / "real.json"
    real.write_text("old")
    real.chmod(0o640)
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert write_text_atomic(link, "new") == link
    assert link.is_symlink() and real.read_text() == "new"
    assert stat.S_IMODE(real.stat().st_mode) == 0o640


def test_a_scenario_is_not_written_over_a_pipe(tmp_path, capsys) -> None:
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    assert main(["scenario", "generate", "-o", str(fifo)]) == 2
    assert _one_error_line(capsys, "scenario") == (
        f"{fifo}: cannot write (exists and is not a regular file)"
    )
    assert stat.S_ISFIFO(fifo.stat().st_mode)


# ------------------------------------------------- checked before any work starts
def test_an_unusable_run_folder_is_refused_before_the_run(tmp_path, capsys) -> None:
    afile = tmp_path / "afile"
    afile.write_text("mine")
    cases = [
        (["bench", "--trials", "1", "--methods", "droan-gl", "--out", str(afile)], "bench"),
        (["characterise", "--out", str(afile / "sub")], "characterise"),
        (["demo", "--out", str(afile)], "demo"),
        (["replay", str(tmp_path / "no.bag"), "--out", str(afile)], "replay"),
    ]
    for argv, command in cases:
        t0 = time.perf_counter()
        assert main(argv) == 2
        line = _one_error_line(capsys, command)
        assert line.startswith(f"{afile}: not a directory"), line
        assert time.perf_counter() - t0 < 5.0  # no mission flown, no field fitted
    assert afile.read_text() == "mine"


def test_check_output_dir(tmp_path) -> None:
    assert check_output_dir(tmp_path / "new" / "deeper", "--out") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # creates nothing
    (tmp_path / "f").write_text("")
    with pytest.raises(NotADirectoryError, match=r"not a directory \(--out names a folder\)"):
        check_output_dir(tmp_path / "f", "--out")
    with pytest.raises(NotADirectoryError, match="so --out .*f/x/y cannot be created") as info:
        check_output_dir(tmp_path / "f" / "x" / "y", "--out")
    assert info.value.filename == str(tmp_path / "f")


@pytest.mark.parametrize(
    ("argv", "command", "limit"),
    [
        (
            ["characterise", "--samples-per-pass", "100000000"],
            "characterise",
            "MAX_SAMPLES_PER_PASS",
        ),
        (["characterise", "--noise-std", "nan"], "characterise", "--noise-std: must be finite"),
        (["bench", "--trials", "20000", "--scenario", "x.toml"], "bench", "MAX_TRIALS"),
        (["bench", "--workers", "100000"], "bench", "MAX_WORKERS_PER_CORE"),
        (["bench", "--workers", "0"], "bench", "workers: must be an integer in [1,"),
        (["bench", "--resolution", "100000x100000"], "bench", "--resolution: sizes must be"),
        (["attribution", "--events", "1000000"], "attribution", "MAX_EVENTS"),
        (["attribution", "--max-flights", "1000000"], "attribution", "MAX_FLIGHTS"),
        (["demo", "--calibration-s", "1e9"], "demo", "MAX_CALIBRATION_S"),
        (["demo", "--calibration-s", "nan"], "demo", "--calibration-s"),
    ],
)
def test_absurd_sizes_are_refused_at_once_with_the_limit_named(
    tmp_path, capsys, argv, command, limit
) -> None:
    t0 = time.perf_counter()
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    assert limit in _one_error_line(capsys, command)
    assert time.perf_counter() - t0 < 5.0
    assert not (tmp_path / "out").exists()


def test_a_size_that_is_no_integer_is_a_usage_error(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["characterise", "--samples-per-pass", "1e8"])
    assert info.value.code == 2
    assert "--samples-per-pass: invalid int value: '1e8'" in capsys.readouterr().err


# --------------------------------------------------------- user text printed as is
HOSTILE = "fan [/bold] \x1b[31mred"
SHOWN = "fan [/bold] \\x1b[31mred"


def test_hostile_scenario_names_are_printed_literally(tmp_path, capsys) -> None:
    import dataclasses

    from dfm2.eval.warehouse.demo import demo_scenario_path
    from dfm2.sim.drone.scenario_io import load_scenario, save_scenario

    scenario = load_scenario(demo_scenario_path())
    path = save_scenario(dataclasses.replace(scenario, name=HOSTILE), tmp_path / "h [b].toml")
    assert main(["scenario", "validate", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"OK {path}: {SHOWN}:" in " ".join(out.split()) and "\x1b" not in out
    # the demo's header line, up to a refusal before the flight (--record exists)
    (tmp_path / "taken.bag").mkdir()
    library = tmp_path / "lib [bold]\x1b.db"
    argv = ["demo", "--method", "droan-gl", "--scenario", str(path), "--library", str(library)]
    argv += ["--record", str(tmp_path / "taken.bag"), "--out", str(tmp_path / "o")]
    assert main(argv) == 2
    captured = capsys.readouterr()
    header = " ".join(captured.out.split())
    assert f"dfm2 demo: {SHOWN} ({path})" in header, header
    assert "lib [bold]\\x1b.db" in header and "\x1b" not in captured.out
    assert "--record" in captured.err
