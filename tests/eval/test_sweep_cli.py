"""``dfm2 sweep`` from the command line: the cells of a file, and a bad file or option
refused in one line naming it, before anything runs."""

from __future__ import annotations

from pathlib import Path

from dfm2.cli import main

REPO = Path(__file__).resolve().parents[2]


def test_list_prints_every_cell_and_runs_nothing(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sweep"
    args = ["sweep", str(REPO / "sweeps" / "corridor-tiny.toml"), "--list", "--out", str(out)]
    assert main(args) == 0
    names = capsys.readouterr().out.split()
    assert [n.rsplit("-", 1)[0] for n in names] == [
        "hazard_weight=0.3,first_seed=201",
        "hazard_weight=0.3,first_seed=202",
        "hazard_weight=0.6,first_seed=201",
        "hazard_weight=0.6,first_seed=202",
    ]
    assert not out.exists()


def test_a_malformed_file_is_one_line_naming_file_and_key(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[grid]\n"agent.hazard.kappa" = "high"\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = "".join(capsys.readouterr().err.splitlines())  # one line, however wrapped
    assert f"{bad}: grid.'agent.hazard.kappa': needs a non-empty list of values" in err
    assert not (tmp_path / "o").exists()


def test_bad_options_are_refused_by_name(tmp_path: Path, capsys) -> None:
    tiny = str(REPO / "sweeps" / "corridor-tiny.toml")
    out = ["--out", str(tmp_path / "o")]
    assert main(["sweep", tiny, "--executor", "dask", *out]) == 2
    assert "executor: unknown executor 'dask'" in capsys.readouterr().err
    assert main(["sweep", tiny, "--cells-at-once", "0", *out]) == 2
    assert "--cells-at-once: must be >= 1, got 0" in capsys.readouterr().err
    assert main(["sweep", tiny, "--limit", "-1", *out]) == 2
    assert "--limit: must be an integer >= 0, got -1" in capsys.readouterr().err
