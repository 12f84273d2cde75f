"""`dfm2 demo`: the two-fan mission end to end from the CLI — pushed by the first
fan, not fooled by the second, and with the carried library not fooled at the
first fan of the next mission either."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dfm2.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def first_mission(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("demo") / "run1"
    assert main(["demo", "--out", str(out), "--json"]) == 0
    return out, json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_demo_learns_the_first_fan_and_is_not_fooled_by_the_second(first_mission, capsys) -> None:
    out, doc = first_mission
    report, agent = doc["report"], doc["agent"]
    assert report["outcome"] == "goal", report
    first, second = report["first_encounter_peak_nu"], report["second_encounter_peak_nu"]
    assert first > 3 * report["theta_m"]  # the first fan really pushed the robot
    assert second <= 0.5 * first, (first, second)
    assert [e["label"] for e in report["encounters"]] == ["industrial floor fan"] * 2
    assert agent["library"][0]["description"] == "industrial floor fan"
    assert any(abs(i["centroid_m"][0] - 22.0) < 1.5 for i in agent["reidentified"]["instances"])
    for name in ("config.json", "library.db", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    for name in ("trajectory.png", "signal.png"):
        assert (out / name).read_bytes()[:8] == PNG, name
    config = json.loads((out / "config.json").read_text())
    assert config["command"] == "demo" and config["settings"]["method"] == "dfm2"
    dfm2 = config["agents"]["dfm2"]  # the fully resolved agent config, rebuildable
    assert dfm2["hazard_term"] == "field" and dfm2["library_mode"] == "carry"
    from dfm2.agent import AgentConfig, method_config

    assert AgentConfig.from_dict(dfm2) == method_config("dfm2", library_mode="carry")


@pytest.mark.slow
def test_a_carried_library_is_not_fooled_at_the_first_fan_either(first_mission, capsys):
    out, doc = first_mission
    capsys.readouterr()
    lib = out / "library.db"
    out2 = out.parent / "run2"
    assert main(["demo", "--out", str(out2), "--library", str(lib), "--json", "--no-figures"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["library"] == str(lib) and report["library_entries"] >= 1
    for key in ("first_encounter_peak_nu", "second_encounter_peak_nu", "theta_m", "encounters"):
        assert key in report
    assert not (out2 / "library.db").exists()  # the given library was used
    agent = json.loads((out2 / "summary.json").read_text())["agent"]
    first_fan = [
        i for i in agent["reidentified"]["instances"] if abs(i["centroid_m"][0] - 10) < 1.5
    ]
    reached = report["encounters"][0]["reached_at_s"]
    assert first_fan and min(i["first_seen_s"] for i in first_fan) < reached - 2.0
    assert report["outcome"] == "goal"
    before = doc["report"]["first_encounter_peak_nu"]
    assert report["first_encounter_peak_nu"] <= 0.5 * before, (before, report)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seed", "0"], "--seed"),
        (["--method", "no-such-method"], "--method"),
        (["--resolution", "big"], "--resolution"),
        (["--calibration-s", "0"], "--calibration-s"),
    ],
)
def test_demo_rejects_bad_arguments(tmp_path: Path, capsys, args, message) -> None:
    assert main(["demo", "--out", str(tmp_path / "x"), "--no-figures", *args]) == 2
    assert message in capsys.readouterr().err


def test_demo_names_a_malformed_scenario_file(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[world]\nsize_m = [10.0, 5.0]\n')
    assert main(["demo", "--out", str(tmp_path / "x"), "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "size_m" in err


def test_demo_config_file_gives_settings_and_agent_back(tmp_path, monkeypatch) -> None:
    """``dfm2 demo --config`` reads the settings and the saved agent (options win);
    the mission itself is replaced here, the slow tests fly it."""
    import dfm2.eval.warehouse.demo as demo
    from dfm2.agent import method_config
    from dfm2.eval.common.run_config import RunConfig

    agent = method_config("dfm2", kappa=4.0).to_dict()
    settings = {"seed": 3, "method": "dfm2", "resolution": [96, 72], "calibration_s": 5.0}
    RunConfig("demo", {**settings, "scenario": None, "library": None}, {"dfm2": agent}).write(
        tmp_path
    )
    seen: dict = {}
    monkeypatch.setattr(demo, "run_mission_demo", lambda **kw: seen.update(kw) or {"report": {}})
    out = str(tmp_path / "o")
    assert main(["demo", "--config", str(tmp_path), "--seed", "5", "--out", out]) == 0
    assert seen["seed"] == 5 and seen["resolution"] == (96, 72) and seen["calibration_s"] == 5.0
    assert seen["agent_config"]["hazard"]["kappa"] == 4.0 and seen["scenario_path"] is None
    assert main(["demo", "--config", str(tmp_path / "missing.json")]) == 2
