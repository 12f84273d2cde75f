"""`--rerun PATH.rrd` (dfm2.eval.common.rerun_log): what a recording holds, read back
with rerun's own reader — a short log replayed through the agent, and a learned field
with its event and cause voxels."""

from __future__ import annotations

import numpy as np
import pytest

from dfm2.cli import main
from dfm2.disturbance import VoxelKernelField
from dfm2.eval.common.rerun_log import RerunRecording, check_new_recording
from dfm2.eval.common.rerun_scene import best_scores, event_lines, field_cloud, value_colors
from dfm2.eval.rosbag.read import MissionLog
from dfm2.eval.rosbag.replay import log_calibration, replay_log
from dfm2.eval.warehouse.mission import MissionOutputs
from dfm2.library import DangerEntry, DangerLibrary
from dfm2.monitor.buffer import Frame
from rrd_helpers import read_rrd, values

N, H, W = 20, 6, 8
K = np.array([[10.0, 0.0, 3.5], [0.0, 10.0, 2.5], [0.0, 0.0, 1.0]])
R_WORLD_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # looks along +x
OFFSET_M = np.array([0.0, 0.05, 0.0])  # the setpoint is 5 cm to the left of the robot


def _log() -> MissionLog:
    """20 odometry samples at 20 Hz along +x, a setpoint 5 cm off, a frame every
    second sample (depth 2 m, one pixel without a return)."""
    t = 0.05 * np.arange(N)
    x = np.stack([1.0 + 0.1 * np.arange(N), np.zeros(N), np.full(N, 1.5)], axis=1)
    frames = []
    for k in range(0, N, 2):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R_WORLD_CAM, x[k]
        depth = np.full((H, W), 2.0, np.float32)
        depth[0, 0] = np.inf
        rgb = np.full((H, W, 3), 10 * k, np.uint8)
        frames.append(Frame(float(t[k]), rgb, depth, K.copy(), T))
    zeros = np.zeros((N, 3))
    return MissionLog(t, x, zeros, zeros, zeros, None, t.copy(), x + OFFSET_M, frames)


def test_a_replayed_log_is_recorded_step_by_step(tmp_path) -> None:
    from dfm2.agent import method_config

    log, path = _log(), tmp_path / "replay.rrd"
    with RerunRecording(path) as rec:
        result = replay_log(
            log, method_config("droan-gl"), log_calibration(log, 0.01), None, None, rec.on_step
        )
        rec.finish(result.summary)
    rows = read_rrd(path)
    traj = values(rows["/world/trajectory"], "LineStrips3D:strips")
    assert len(traj) == 1 and len(traj[0][0]) == N
    np.testing.assert_allclose(traj[0][0], log.position_m, atol=1e-6)
    robot = rows["/world/robot"]
    assert [r["sim_time"] for r in robot if "sim_time" in r] == pytest.approx(list(log.t_s))
    translation = np.concatenate(values(robot, "Transform3D:translation"))
    np.testing.assert_allclose(translation, log.position_m, atol=1e-6)
    quaternion = np.concatenate(values(robot, "Transform3D:quaternion"))
    np.testing.assert_allclose(quaternion, [[0, 0, 0, 1]] * N)
    setpoints = values(rows["/world/plan/setpoints"], "LineStrips3D:strips")[0][0]
    np.testing.assert_allclose(setpoints, log.setpoint_m, atol=1e-6)
    nu = np.concatenate(values(rows["/signal/nu"], "Scalars:scalars"))
    theta = np.concatenate(values(rows["/signal/theta"], "Scalars:scalars"))
    np.testing.assert_allclose(nu, np.full(N, 0.05), atol=1e-9)  # the setpoint offset
    np.testing.assert_allclose(theta, np.full(N, 0.01))
    assert [r["sim_time"] for r in rows["/world/camera/rgb"]] == pytest.approx(list(log.t_s[::2]))
    depth = rows["/world/camera/depth"][1]
    want = np.full((H, W), 2.0, np.float32)
    want[0, 0] = 0.0  # no return: 0, rerun's "no depth"
    np.testing.assert_array_equal(
        np.frombuffer(bytes(depth["DepthImage:buffer"][0]), np.float32), want.ravel()
    )
    assert depth["DepthImage:meter"] == [1.0]
    assert (depth["DepthImage:format"][0]["width"], depth["DepthImage:format"][0]["height"]) == (
        W,
        H,
    )
    cam = rows["/world/camera"][3]
    np.testing.assert_allclose(np.reshape(cam["Pinhole:image_from_camera"][0], (3, 3)).T, K)
    assert cam["Pinhole:resolution"] == [[W, H]]
    np.testing.assert_allclose(np.reshape(cam["Transform3D:mat3x3"][0], (3, 3)).T, R_WORLD_CAM)
    assert rows["/world/camera/rgb"][2]["EncodedImage:media_type"] == ["image/jpeg"]
    assert "/world/map/occupancy" not in rows  # a replay plans nothing: no occupancy map
    assert "/events" not in rows and not result.summary["events"]


def _fan_library() -> tuple[DangerLibrary, np.ndarray, VoxelKernelField]:
    """A library of one "floor fan" whose field (ℓxy 1 m, ℓz 0.5 m) was fitted around
    one cause voxel at (5, 0, 0.5)."""
    rng = np.random.default_rng(3)
    centers = np.array([[5.0, 0.0, 0.5]])
    X = centers + rng.uniform(-2.0, 2.0, (200, 3)) * [1.0, 1.0, 0.5]
    q = ((X[:, :2] - centers[0, :2]) ** 2).sum(1) / 1.0 + (X[:, 2] - 0.5) ** 2 / 0.25
    d = 0.3 * np.exp(-0.5 * q) + 0.02 + rng.normal(0.0, 0.005, len(X))
    field = VoxelKernelField(fixed_length_scales_m=(1.0, 0.5)).fit(centers, X, d)
    library = DangerLibrary("test-space", 4)
    entry = DangerEntry(
        description="floor fan",
        embedding=np.array([1.0, 0.0, 0.0, 0.0], np.float32),
        encoder_id="test-space",
        signal_kind="tracking_error",
        field=field.to_params(),
        cause_centers_m=centers,
    )
    library.add(entry)
    return library, centers, field


def test_an_event_its_cause_voxels_and_its_learned_field_are_recorded(tmp_path) -> None:
    library, centers, field = _fan_library()
    entry_id = library.entry_ids[0]
    events = [
        {
            "index": 0,
            "onset_s": 2.0,
            "offset_s": 3.5,
            "peak_nu": 0.41,
            "cause": "floor fan",
            "fit": {"length_scale_xy_m": 1.0, "length_scale_z_m": 0.5, "A": 0.3, "b": 0.02},
            "entry_id": entry_id,
            "applied_at_s": 4.0,
        },
        {"index": 1, "onset_s": 6.0, "offset_s": 6.2, "peak_nu": 0.06, "skipped": "weak event"},
    ]
    path = tmp_path / "events.rrd"
    with RerunRecording(path) as rec:
        landed = rec.log_events(events, library)
        rec.log_fields(library, (), landed)
    assert landed == {entry_id: 4.0}
    rows = read_rrd(path)
    texts = [(r["sim_time"], r["TextLog:text"][0], r["TextLog:level"][0]) for r in rows["/events"]]
    assert [(t, level) for t, _, level in texts] == [
        (2.0, "WARN"),
        (3.5, "INFO"),
        (6.0, "WARN"),
        (6.2, "INFO"),
    ]
    assert "peak ν 0.410 m, cause 'floor fan'" in texts[0][1]
    assert "ℓxy 1.00 m, ℓz 0.50 m, A 0.3000" in texts[1][1]
    assert texts[3][1] == "event 1 ends at 6.20 s; skipped: weak event"
    (cause,) = rows["/world/causes/0"]
    assert cause["sim_time"] == 4.0 and cause["Points3D:positions"] == [[5.0, 0.0, 0.5]]
    (cloud,) = rows["/world/fields/entry-0"]
    points = np.asarray(cloud["Points3D:positions"])
    assert cloud["sim_time"] == 4.0 and len(points) > 50
    # one kernel exp(−½ Q): |μ − b| ≥ 10 % of its peak ⇔ Q ≤ 2 ln 10, inside the ellipsoid
    dx = points - centers[0]
    q = (dx[:, :2] ** 2).sum(1) / 1.0**2 + dx[:, 2] ** 2 / 0.5**2
    assert q.max() <= 2 * np.log(10) + 1e-3
    want, _ = field_cloud(field)
    np.testing.assert_allclose(points, want, atol=1e-5)
    nearest = np.argmin(np.linalg.norm(dx, axis=1))
    assert cloud["Points3D:colors"][nearest] == max(cloud["Points3D:colors"])  # brightest


def test_field_cloud_keeps_the_rise_above_a_tenth_of_the_peak() -> None:
    _, centers, field = _fan_library()
    points, mu = field_cloud(field, max_points=5_000)
    b = field.offset_
    rise = np.abs(mu - b)
    assert len(points) <= 5_000 and rise.min() >= 0.1 * rise.max()
    assert field.predict(centers)[0] == pytest.approx(mu.max(), rel=0.05)  # peak at the voxel
    lo, hi = field.support_box_m
    assert np.all(points >= lo - 1e-9) and np.all(points <= hi + 1e-9)


def test_colours_and_scores_cover_the_value_range() -> None:
    c = value_colors([0.0, 0.5, 1.0, np.nan], 0.0, 1.0, "gray")
    assert c.dtype == np.uint8 and c[:, 0].tolist() == [0, 128, 255, 0]
    np.testing.assert_array_equal(value_colors([2.0, -1.0], 0.0, 1.0, "gray")[:, 0], [255, 0])
    np.testing.assert_array_equal(best_scores([[0.2, np.nan], [np.nan, np.nan]]), [0.2, -np.inf])
    assert best_scores(np.zeros((3, 0))).tolist() == [-np.inf] * 3
    onset, end = event_lines(2, {"onset_s": 1.0, "offset_s": 2.0, "peak_nu": 0.5})
    assert onset == "event 2: ν > θ from 1.00 s, peak ν 0.500 m" and end == "event 2 ends at 2.00 s"


def test_a_recording_is_never_overwritten_and_is_refused_before_a_bag_is_made(tmp_path) -> None:
    (tmp_path / "old.rrd").write_bytes(b"kept")
    with pytest.raises(FileExistsError, match="--rerun: .*old.rrd exists; a recording is never"):
        RerunRecording(tmp_path / "old.rrd")
    assert (tmp_path / "old.rrd").read_bytes() == b"kept"
    with pytest.raises(
        ValueError, match="--rerun: .*run.mcap: a rerun recording is a file ending in .rrd"
    ):
        check_new_recording(tmp_path / "run.mcap")
    with pytest.raises(FileNotFoundError, match="--rerun: folder .*missing does not exist"):
        check_new_recording(tmp_path / "missing" / "a.rrd")
    with pytest.raises(FileExistsError, match="old.rrd exists"):
        MissionOutputs(tmp_path / "bag", tmp_path / "old.rrd")
    assert not (tmp_path / "bag").exists()  # the bag was never started


def test_the_corridor_suite_refuses_to_record(tmp_path, capsys) -> None:
    for flag in ("--rerun", "--record"):
        code = main(
            [
                "bench",
                "--suite",
                "corridor",
                flag,
                str(tmp_path / "x"),
                "--out",
                str(tmp_path / "run"),
            ]
        )
        assert code == 2 and f"{flag}: only the warehouse suite records" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
