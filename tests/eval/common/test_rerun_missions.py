"""`--rerun` on `dfm2 demo`, `dfm2 replay` and `dfm2 bench`: the recordings, read back
with rerun's own reader, hold every entity of the tree (docs/rerun.md) with the run's
values, and recording changes nothing in the run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dfm2.cli import main
from dfm2.eval.common.suite import read_trials
from dfm2.eval.rosbag import RosConventions, read_bag_summary
from rrd_helpers import read_rrd, values

ONLINE = {  # every online recording holds these (a replay all but the planner's two)
    "/world",
    "/world/robot",
    "/world/trajectory",
    "/world/plan/setpoint",
    "/world/plan/setpoints",
    "/world/plan/committed",
    "/world/map/occupancy",
    "/world/map/semantic",
    "/world/map/hotspots",
    "/world/camera",
    "/world/camera/rgb",
    "/world/camera/depth",
    "/signal/nu",
    "/signal/theta",
    "/events",
}
LEARNED = {"/world/causes/0", "/world/fields/entry-0"}  # the fan, learned at event 0


def _json_run(capsys, args: list[str]) -> dict:
    capsys.readouterr()
    assert main(args) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> dict:
    """The demo at 120 x 90 (it learns the fan there) recorded as a bag and a .rrd;
    the bag replayed with and without --rerun."""
    out = tmp_path_factory.mktemp("rerun")
    args = ["demo", "--resolution", "120x90", "--no-figures", "--json", "--out", str(out / "run")]
    assert main([*args, "--record", str(out / "bag"), "--rerun", str(out / "demo.rrd")]) == 0
    report = json.loads((out / "run" / "summary.json").read_text())["report"]
    replay = ["replay", str(out / "bag"), "--json", "--no-figures"]
    assert main([*replay, "--out", str(out / "r1"), "--rerun", str(out / "replay.rrd")]) == 0
    assert main([*replay, "--out", str(out / "r2")]) == 0
    replays = [json.loads((out / r / "summary.json").read_text())["report"] for r in ("r1", "r2")]
    return {"out": out, "report": report, "replayed": replays[0], "plain": replays[1]}


@pytest.mark.slow
def test_the_demo_recording_holds_every_entity_with_the_runs_values(demo) -> None:
    out, report = demo["out"], demo["report"]
    assert report["rerun"] == str(out / "demo.rrd") and report["library_entries"] == 1
    rows = read_rrd(out / "demo.rrd")
    assert set(rows) >= ONLINE | LEARNED
    n_odom = read_bag_summary(out / "bag").topics[RosConventions().odometry][1]
    (traj,) = values(rows["/world/trajectory"], "LineStrips3D:strips")
    assert len(traj[0]) == n_odom == len(values(rows["/world/robot"], "Transform3D:translation"))
    path = np.sum(np.linalg.norm(np.diff(np.asarray(traj[0]), axis=0), axis=1))
    assert path == pytest.approx(report["path_length_m"], rel=0.03)
    theta = np.concatenate(values(rows["/signal/theta"], "Scalars:scalars"))
    np.testing.assert_allclose(theta, report["theta_m"], rtol=1e-12)
    nu = np.concatenate(values(rows["/signal/nu"], "Scalars:scalars"))
    # ∫ (ν − θ)⁺ dt at the 20 Hz control rate (the last step is logged twice: the final
    # observation, which no one acts on, shows the ν of the step before)
    excess = np.maximum(nu[:-1] - report["theta_m"], 0.0).sum() * 0.05
    assert excess == pytest.approx(report["cum_disturbance_m"], rel=1e-6)
    texts = [r["TextLog:text"][0] for r in rows["/events"]]
    assert len(texts) == 2 * report["events"]
    assert "cause 'industrial floor fan'" in texts[0]
    first = report["event_list"][0]
    assert f"ℓxy {first['length_scale_xy_m']:.2f} m" in texts[1]
    (cause,) = rows["/world/causes/0"]
    assert cause["sim_time"] > first["offset_s"]  # the slow loop's result lands later
    summary = json.loads((out / "run" / "summary.json").read_text())["agent"]
    assert len(cause["Points3D:positions"]) == summary["library"][0]["n_voxels"]
    n_frames = len(rows["/world/camera/rgb"])
    assert n_frames == len(rows["/world/camera/depth"]) >= 9 * report["duration_s"]  # 10 Hz
    hot = [r for r in rows["/world/map/hotspots"] if r.get("Points3D:positions")]
    assert hot and min(r["sim_time"] for r in hot) >= cause["sim_time"] - 1e-9  # once learned


@pytest.mark.slow
def test_the_replay_recording_holds_the_log_and_recording_changes_nothing(demo) -> None:
    out, replayed, plain = demo["out"], demo["replayed"], demo["plain"]
    assert replayed["event_list"] == plain["event_list"]  # recording changed nothing
    assert replayed["library_entries"] == plain["library_entries"] == 1
    rows = read_rrd(out / "replay.rrd")
    planner = {"/world/plan/committed", "/world/map/occupancy"}
    assert (ONLINE - planner) | LEARNED <= set(rows) and not planner & set(rows)
    n_odom = read_bag_summary(out / "bag").topics[RosConventions().odometry][1]
    assert len(values(rows["/world/trajectory"], "LineStrips3D:strips")[0][0]) == n_odom
    assert len(rows["/world/camera/rgb"]) == replayed["frames"]
    theta = np.concatenate(values(rows["/signal/theta"], "Scalars:scalars"))
    np.testing.assert_allclose(theta, replayed["theta_m"], rtol=1e-12)


@pytest.mark.slow
def test_bench_records_each_trial_and_recording_changes_nothing(tmp_path) -> None:
    args = ["bench", "--trials", "1", "--methods", "droan-gl", "--resolution", "64x48"]
    args += ["--workers", "1", "--json"]
    rrd, bag = tmp_path / "rrd", tmp_path / "bags"
    extra = ["--rerun", str(rrd), "--record", str(bag)]
    assert main([*args, *extra, "--out", str(tmp_path / "run")]) == 0
    assert main([*args, "--out", str(tmp_path / "plain")]) == 0
    recorded, plain = read_trials(tmp_path / "run")[0], read_trials(tmp_path / "plain")[0]
    for key in ("outcome", "arrival_time_s", "path_length_m", "cum_tracking_error_m"):
        assert recorded[key] == plain[key], key
    assert recorded["trajectory_xy"] == plain["trajectory_xy"]
    rows = read_rrd(rrd / "droan-gl" / "trial-000.rrd")
    n_odom = read_bag_summary(bag / "droan-gl" / "trial-000").topics[RosConventions().odometry][1]
    (traj,) = values(rows["/world/trajectory"], "LineStrips3D:strips")
    assert len(traj[0]) == n_odom
    assert rows["/world/robot"][-1]["sim_time"] == pytest.approx(
        recorded["arrival_time_s"], abs=0.06
    )
    assert main([*args, "--rerun", str(rrd), "--out", str(tmp_path / "again")]) == 2
