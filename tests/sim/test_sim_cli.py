"""``dfm2 scenario generate|validate`` through ``dfm2.cli.main``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

import dfm2.cli
from dfm2.sim import cli as sim_cli
from dfm2.sim.drone.scenario_io import load_scenario, loads_scenario
from dfm2.sim.drone.warehouse import generate

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(autouse=True)
def _only_scenario_commands(monkeypatch: pytest.MonkeyPatch) -> None:
    """The real ``main`` with only this group registered (the lead adds it to cli.py)."""
    monkeypatch.setattr(dfm2.cli, "_COMMAND_GROUPS", (("dfm2.sim.cli", "register"),))


def test_register_on_a_fresh_parser() -> None:
    parser = argparse.ArgumentParser(prog="x")
    sim_cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["scenario", "generate", "--seed", "4", "-o", "f.toml"])
    assert (args.seed, args.output, args.func) == (4, Path("f.toml"), sim_cli._cmd_generate)
    args = parser.parse_args(["scenario", "validate", "f.toml"])
    assert args.file == Path("f.toml") and args.func is sim_cli._cmd_validate


def test_generate_prints_toml_and_a_summary(capsys: pytest.CaptureFixture) -> None:
    assert dfm2.cli.main(["scenario", "generate", "--seed", "3"]) == 0
    captured = capsys.readouterr()
    assert loads_scenario(captured.out) == generate(3)
    summary = captured.err.strip()
    assert "\n" not in summary and "warehouse-seed3: 7 aisles, 14 racks" in summary
    s = generate(3)
    n_decoys = sum(c.decoy for c in s.clutter)
    assert f"{len(s.clutter) - n_decoys} clutter objects" in summary
    assert f"{len(s.hazards)} hazards (" in summary and f"{n_decoys} decoys" in summary
    assert " fan" in summary


def test_generate_writes_a_file_that_validates(tmp_path: Path, capsys) -> None:
    out = tmp_path / "w.toml"
    assert dfm2.cli.main(["scenario", "generate", "--seed", "2", "-o", str(out)]) == 0
    assert load_scenario(out) == generate(2)
    assert f"wrote {out}" in capsys.readouterr().err
    assert dfm2.cli.main(["scenario", "validate", str(out)]) == 0
    assert capsys.readouterr().out.startswith(f"OK {out}: warehouse-seed2: 7 aisles")


@pytest.mark.parametrize("name", ["single_fan_aisle.toml", "warehouse_seed1.toml"])
def test_validate_the_example_files(name: str, capsys) -> None:
    assert dfm2.cli.main(["scenario", "validate", str(SCENARIOS / name)]) == 0
    assert capsys.readouterr().out.startswith("OK ")


def test_validate_a_broken_file_names_the_key(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    text = (SCENARIOS / "single_fan_aisle.toml").read_text()
    bad.write_text(text.replace("fov_deg = 90.0", "fov_deg = 200.0"))
    assert dfm2.cli.main(["scenario", "validate", str(bad)]) == 2
    err = " ".join(capsys.readouterr().err.split())  # rich may wrap long lines
    assert "bad.toml: camera.fov_deg: must be in (10, 170), got 200" in err
    assert "Traceback" not in err


def test_validate_reports_unknown_keys_and_bad_syntax(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    text = (SCENARIOS / "single_fan_aisle.toml").read_text()
    bad.write_text(text.replace('kind = "fan"', 'kind = "fan"\n"[bold]colour" = "red"'))
    assert dfm2.cli.main(["scenario", "validate", str(bad)]) == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "hazards[0].[bold]colour: unknown key" in err  # markup is printed literally
    bad.write_text("name = \n")
    assert dfm2.cli.main(["scenario", "validate", str(bad)]) == 2
    assert "bad.toml: invalid TOML" in " ".join(capsys.readouterr().err.split())
    assert dfm2.cli.main(["scenario", "validate", str(tmp_path / "none.toml")]) == 2
    assert "none.toml: cannot read" in " ".join(capsys.readouterr().err.split())


def test_generate_refuses_seed_zero_and_bad_outputs(tmp_path: Path, capsys) -> None:
    assert dfm2.cli.main(["scenario", "generate", "--seed", "0"]) == 2
    captured = capsys.readouterr()
    assert "seed: must be an integer >= 1" in captured.err and captured.out == ""
    missing = tmp_path / "no" / "w.toml"
    assert dfm2.cli.main(["scenario", "generate", "-o", str(missing)]) == 2
    assert "cannot write" in " ".join(capsys.readouterr().err.split())


def test_show_writes_a_top_down_png_with_the_jet_footprints(tmp_path: Path, capsys) -> None:
    out = tmp_path / "layout.png"
    src = SCENARIOS / "single_fan_aisle.toml"
    assert dfm2.cli.main(["scenario", "show", str(src), "-o", str(out), "--height", "1.2"]) == 0
    png = out.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    assert str(out) in capsys.readouterr().out
    from dfm2.sim.drone.layout import wind_speed_grid

    xs, ys, speed = wind_speed_grid(load_scenario(src), 1.2)
    assert speed.shape == (len(ys), len(xs)) and speed.max() > 3.0  # the fan's jet is drawn
    j = int(np.argmin(np.abs(xs - 15.0)))
    assert speed[ys < 2.0, j].max() < 0.5  # nothing behind the fan (in the rack)


def test_show_rejects_a_height_outside_the_world(tmp_path: Path, capsys) -> None:
    src = SCENARIOS / "single_fan_aisle.toml"
    assert dfm2.cli.main(["scenario", "show", str(src), "--height", "9", "-o", "x.png"]) == 2
    assert "--height" in capsys.readouterr().err
