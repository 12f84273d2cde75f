"""Run folders' config.json: written with every agent's resolved config, read back by
``--config`` (command-line options win), bad files refused by name."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from dfm2.cli import main
from dfm2.eval.common.cli import SuiteDefaults, suite_settings
from dfm2.eval.common.run_config import RunConfig
from dfm2.eval.common.suite import read_trials
from dfm2.eval.warehouse.bench import BenchConfig, agent_config, config_from_file, run_config


def _args(**given: object) -> argparse.Namespace:
    keys = ("methods", "trials", "first_seed", "resolution", "scenario", "library_mode")
    return argparse.Namespace(**{**{k: None for k in keys}, "workers": 1, **given})


def test_round_trip_and_every_agent_resolved(tmp_path: Path) -> None:
    config = BenchConfig(trials=2, methods=("droan-gl", "dfm2"), workers=1, cruise_speed_mps=1.0)
    saved = run_config(config)
    saved.write(tmp_path)
    back = RunConfig.read(tmp_path, "bench warehouse")  # the folder or its file
    assert back == RunConfig.read(tmp_path / "config.json", "bench warehouse") == saved
    assert set(back.agents) == {"droan-gl", "dfm2"}
    dfm2 = back.agents["dfm2"]
    assert dfm2["planner"]["cruise_speed_mps"] == 1.0 and dfm2["library_mode"] == "carry"
    rebuilt = config_from_file(back)
    assert rebuilt.trials == 2 and rebuilt.methods == ("droan-gl", "dfm2")
    assert agent_config(rebuilt, "dfm2") == agent_config(config, "dfm2")


def test_a_saved_agent_config_replaces_the_registry(tmp_path: Path) -> None:
    saved = run_config(BenchConfig(trials=1, methods=("dfm2",), workers=1))
    saved.agents["dfm2"]["hazard"]["kappa"] = 7.5
    config = config_from_file(saved)
    assert agent_config(config, "dfm2").hazard.kappa == 7.5
    assert agent_config(BenchConfig(methods=("dfm2",)), "dfm2").hazard.kappa != 7.5


def test_command_line_options_win_over_the_file() -> None:
    saved = RunConfig("bench warehouse", {"trials": 9, "methods": ["dfm2"], "first_seed": 4})
    defaults = SuiteDefaults(trials=25, methods=(), resolution="240x180")
    settings = suite_settings(_args(trials=2), defaults, {"dfm2", "droan-gl"}, saved)
    assert settings["trials"] == 2 and settings["first_seed"] == 4
    assert settings["methods"] == ("dfm2",) and settings["resolution"] == (240, 180)


def test_a_method_saved_in_the_file_is_known_without_registration() -> None:
    saved = RunConfig("bench warehouse", {"methods": ["my-plugin"]}, {"my-plugin": {}})
    defaults = SuiteDefaults(trials=25, methods=(), resolution="240x180")
    settings = suite_settings(_args(), defaults, {"dfm2"}, saved)
    assert settings["methods"] == ("my-plugin",)
    with pytest.raises(ValueError, match=r"--methods: unknown \['nope'\]"):
        suite_settings(_args(methods="nope"), defaults, {"dfm2"})


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{", "not valid JSON"),
        ('{"command": "demo"}', "not a dfm2 run config"),
        ('{"format": "dfm2-run-config", "version": 99}', "version 99"),
        (
            '{"format": "dfm2-run-config", "version": 1, "command": "demo", "settings": {}}',
            "was written by 'demo', not 'bench warehouse'",
        ),
        (
            '{"format": "dfm2-run-config", "version": 1, "command": "bench warehouse",'
            ' "settings": [], "agents": {}}',
            "must be objects",
        ),
    ],
)
def test_bad_files_are_refused_by_name(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "config.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=rf"--config: .*config\.json.*{message}"):
        RunConfig.read(path, "bench warehouse")
    with pytest.raises(ValueError, match="cannot read"):
        RunConfig.read(tmp_path / "missing.json", "bench warehouse")


@pytest.mark.slow
def test_bench_config_file_reproduces_the_run_and_carries_edits(tmp_path: Path, capsys) -> None:
    common = ["--workers", "1", "--resolution", "64x48", "--json"]
    first = tmp_path / "first"
    assert (
        main(["bench", "--trials", "1", "--methods", "droan-gl", "--out", str(first), *common]) == 0
    )
    again = tmp_path / "again"
    assert main(["bench", "--config", str(first), "--out", str(again), *common]) == 0

    def trials(folder: Path) -> list[dict]:
        rows = read_trials(folder)
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]

    assert trials(again) == trials(first)  # same settings, same agents: the same run
    doc = json.loads((first / "config.json").read_text())
    doc["agents"]["droan-gl"]["planner"]["cruise_speed_mps"] = 0.75
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(doc))
    slow = tmp_path / "slow"
    assert main(["bench", "--config", str(edited), "--out", str(slow), *common]) == 0
    capsys.readouterr()
    saved = json.loads((slow / "config.json").read_text())["agents"]["droan-gl"]
    assert saved["planner"]["cruise_speed_mps"] == 0.75
    assert trials(slow)[0]["arrival_time_s"] > trials(first)[0]["arrival_time_s"] + 5.0


def test_bench_takes_the_suite_from_the_file_and_refuses_other_commands(tmp_path, capsys) -> None:
    RunConfig("demo", {"seed": 1}).write(tmp_path)
    assert main(["bench", "--config", str(tmp_path)]) == 2
    assert "was written by 'demo', not by dfm2 bench" in " ".join(capsys.readouterr().err.split())
    assert RunConfig.read(tmp_path).command == "demo"  # no command asked: any is read
