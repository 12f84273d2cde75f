"""`dfm2 characterise`: the synthetic characterisation runs end to end from the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dfm2.cli import main


@pytest.mark.slow
def test_demo_writes_results_and_figure_and_recovers_truth(tmp_path: Path, capsys) -> None:
    out = tmp_path / "demo"
    assert main(["characterise", "--seed", "3", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "length_scale_xy_m" in printed and "recognised on sight" in printed
    result = json.loads((out / "results.json").read_text())
    for key in ("length_scale_xy_m", "length_scale_z_m", "intensity"):
        truth, fitted = result["truth"][key], result["fitted"][key]
        assert abs(fitted - truth) / truth < 0.15, key
    assert result["std_at_fan_face"] > result["std_far_away"]
    assert result["transfer"]["n_samples"] == result["n_samples"] + 5
    assert result["transfer"]["heldout_rmse_on_sight"] < 3 * result["truth"]["noise_std"]
    png = (out / "field.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert result["config"]["fan"]["intensity"] == result["truth"]["intensity"]


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--seed", "0"], "--seed"), (["--noise-std", "-1"], "--noise-std")],
)
def test_demo_rejects_bad_arguments(tmp_path: Path, capsys, args, message) -> None:
    assert main(["characterise", "--out", str(tmp_path), "--no-figure", *args]) == 2
    assert message in capsys.readouterr().err
