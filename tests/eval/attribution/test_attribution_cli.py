"""`dfm2 attribution`: registration, caching, JSON output and clear errors."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
from test_attribution_scoring import write_small_dataset

import dfm2.cli
from dfm2.eval.attribution.cli import register


@pytest.fixture
def cli(monkeypatch: pytest.MonkeyPatch):
    """dfm2.cli.main with the attribution command registered."""
    groups = (*dfm2.cli._COMMAND_GROUPS, ("dfm2.eval.attribution.cli", "register"))
    monkeypatch.setattr(dfm2.cli, "_COMMAND_GROUPS", tuple(dict.fromkeys(groups)))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    return dfm2.cli.main


def _err(capsys) -> str:
    """stderr without whitespace (rich wraps long lines, even inside paths)."""
    return "".join(capsys.readouterr().err.split())


def _squeeze(text: str) -> str:
    return "".join(text.split())


def test_register_adds_the_command_with_defaults() -> None:
    parser = argparse.ArgumentParser(prog="dfm2")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["attribution"])
    assert args.dataset is None and args.out is None  # DEFAULT_DATASET / the preset
    assert args.perception is None and args.scoring == "location"  # None: the dataset's
    assert args.reasoner == "offline"
    assert args.lister is None and args.events == 40 and not args.build and not args.json
    assert callable(args.func)


def test_json_run_on_a_cached_dataset_writes_results_and_config(
    cli, tmp_path: Path, capsys
) -> None:
    ds = write_small_dataset(tmp_path / "ds")
    out = tmp_path / "out"
    assert cli(["attribution", "--dataset", str(ds), "--json", "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)  # only the JSON object on stdout
    assert printed["events"] == 4
    assert printed["post_hoc"]["precision_at_1"] == 1.0  # pedestal fan is the nearest candidate
    results = json.loads((out / "results.json").read_text())
    per_event = results["per_event"]
    assert len(per_event) == 4
    for block in ("post_hoc", "anticipative"):
        # the printed metrics are those of the per-event answers saved beside them
        correct = [e[f"{block}_correct"] for e in per_event]
        n_out = sum(len(c) for c in correct)
        assert printed[block]["output_precision"] == pytest.approx(sum(map(sum, correct)) / n_out)
        top1 = [bool(c and c[0]) for c in correct]
        assert printed[block]["precision_at_1"] == pytest.approx(sum(top1) / len(top1))
    assert printed["post_hoc"]["mrr"] == 1.0  # every top answer right: reciprocal rank 1
    config = json.loads((out / "config.json").read_text())
    assert config["lister"] == "offline" and config["eval_config"]["match_similarity"] == 0.8
    assert config["dataset_config"]["n_events_min"] == 4


def test_table_output(cli, tmp_path: Path, capsys) -> None:
    ds = write_small_dataset(tmp_path / "ds")
    assert cli(["attribution", "--dataset", str(ds), "--out", str(tmp_path / "o")]) == 0
    printed = capsys.readouterr()
    assert "Post-hoc (DFM2)" in printed.out and "Anticipative" in printed.out
    assert "MRR" in printed.out
    assert "holds 4 attributable events (< --events 40)" in printed.err


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        (lambda d: d.write_text("not a dir"), "ds: not a directory (--dataset names a folder)"),
        (lambda d: (d.mkdir(), (d / "notes.txt").write_text("x")), "not an attribution dataset"),
        (lambda d: (d.mkdir(), (d / "index.json").write_text("{oops")), "not valid JSON"),
        (
            lambda d: (d.mkdir(), (d / "index.json").write_text('{"schema_version": 99}')),
            "schema_version",
        ),
    ],
    ids=["file", "foreign-dir", "bad-json", "bad-schema"],
)
def test_bad_dataset_dirs_exit_2_with_a_clear_error(
    cli, tmp_path: Path, capsys, setup, message
) -> None:
    d = tmp_path / "ds"
    setup(d)
    assert cli(["attribution", "--dataset", str(d), "--out", str(tmp_path / "o")]) == 2
    assert _squeeze(message) in _err(capsys)


def test_dataset_with_a_missing_event_exits_2(cli, tmp_path: Path, capsys) -> None:
    ds = write_small_dataset(tmp_path / "ds")
    (ds / "events" / "f1-e2" / "truth.json").unlink()
    assert cli(["attribution", "--dataset", str(ds), "--out", str(tmp_path / "o")]) == 2
    assert "truth.jsonnotfound" in _err(capsys)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--reasoner", "nope"], "--reasoner: unknown 'nope'"),
        (["--lister", "nope"], "--lister: unknown 'nope'"),
        (["--events", "0"], "--events"),
        (["--model", "x"], "--model"),
    ],
)
def test_bad_arguments_exit_2(cli, tmp_path: Path, capsys, args, message) -> None:
    ds = write_small_dataset(tmp_path / "ds")
    assert cli(["attribution", "--dataset", str(ds), *args]) == 2
    assert _squeeze(message) in _err(capsys)


def test_vlm_reasoner_without_a_key_exits_2_before_any_work(
    cli, tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    ds = tmp_path / "never-built"
    assert cli(["attribution", "--reasoner", "openai", "--dataset", str(ds)]) == 2
    assert "openai" in _err(capsys).lower()
    assert not ds.exists()


@pytest.mark.slow
def test_build_then_reuse_the_cached_dataset(cli, tmp_path: Path, capsys) -> None:
    ds, out = tmp_path / "ds", tmp_path / "out"
    base = ["attribution", "--dataset", str(ds), "--out", str(out), "--events", "1"]
    assert cli([*base, "--max-flights", "1", "--json"]) == 0
    first = capsys.readouterr()
    assert "building the attribution dataset" in first.err
    assert json.loads(first.out)["events"] >= 1
    built = (ds / "index.json").stat().st_mtime_ns
    assert cli([*base, "--json"]) == 0  # reused: no flight, same index
    second = capsys.readouterr()
    assert "building" not in second.err and (ds / "index.json").stat().st_mtime_ns == built
    assert json.loads(second.out) == json.loads(first.out)


def test_a_dataset_of_another_split_is_refused_naming_both(cli, tmp_path: Path, capsys) -> None:
    ds = write_small_dataset(tmp_path / "ds")  # a test-split dataset
    args = ["attribution", "--dataset", str(ds), "--out", str(tmp_path / "o"), "--split", "tune"]
    assert cli(args) == 2
    assert _squeeze("holds the test split, not tune") in _err(capsys)


def test_both_splits_side_by_side(cli, tmp_path: Path, capsys) -> None:
    write_small_dataset(tmp_path / "ds" / "test")
    tune = write_small_dataset(tmp_path / "ds" / "tune")
    index = json.loads((tune / "index.json").read_text())
    index["config"]["split"] = "tune"
    (tune / "index.json").write_text(json.dumps(index))
    out = tmp_path / "o"
    base = ["attribution", "--dataset", str(tmp_path / "ds"), "--out", str(out), "--split", "both"]
    assert cli([*base, "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert set(printed) == {"tune", "test"} and printed["tune"]["split"] == "tune"
    assert (out / "tune" / "results.json").exists() and (out / "test" / "results.json").exists()
    assert cli(base) == 0
    text = _squeeze(capsys.readouterr().out)
    assert "tuneandtestsplitssidebyside" in text
    post, anti = printed["test"]["post_hoc"]["mrr"], printed["test"]["anticipative"]["mrr"]
    assert f"│all│4│{post:.3f}│{anti:.3f}│4│{post:.3f}│{anti:.3f}│" in text  # same data twice
