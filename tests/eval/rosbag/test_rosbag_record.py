"""`dfm2 demo --record`: the mission as a ROS 2 bag (rosbag2, MCAP) in standard
messages and REP-103/105 frames, read back with rosbags' own reader."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from bag_helpers import calibration, one_fan_truth
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation

from dfm2.cli import main
from dfm2.eval.common.suite import read_trials
from dfm2.eval.rosbag import MissionRecorder, RosConventions, read_bag_summary
from dfm2.eval.rosbag.messages import RosMessages, pose_covariance_6x6, stamp_ns

C = RosConventions()


def _matrix(pose) -> np.ndarray:
    """(4, 4) of a geometry_msgs Pose or Transform."""
    p = getattr(pose, "position", None) or pose.translation
    q = getattr(pose, "orientation", None) or pose.rotation
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = [p.x, p.y, p.z]
    return T


def _t(header) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, dict, dict]:
    """The demo mission at 120 x 90 (the smallest camera with which it learns the fan:
    an accepted fit to compare), recorded; (bag, report, messages by topic)."""
    out = tmp_path_factory.mktemp("demo")
    bag = out / "mission_bag"
    args = ["demo", "--resolution", "120x90", "--no-figures", "--json"]
    assert main([*args, "--out", str(out / "run"), "--record", str(bag)]) == 0
    report = json.loads((out / "run" / "summary.json").read_text())["report"]
    by_topic: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for conn, t_ns, raw in reader.messages():
            by_topic.setdefault(conn.topic, []).append(
                (t_ns, reader.deserialize(raw, conn.msgtype))
            )
    return bag, report, by_topic


@pytest.mark.slow
def test_the_bag_holds_every_stream_in_standard_messages(recorded) -> None:
    bag, report, msgs = recorded
    summary = read_bag_summary(bag)
    assert summary.storage == "mcap" and any(bag.glob("*.mcap"))
    types = {t: ty for t, (ty, _) in summary.topics.items()}
    assert types == {
        C.odometry: "nav_msgs/msg/Odometry",
        C.setpoint: "geometry_msgs/msg/PoseStamped",
        C.image: "sensor_msgs/msg/Image",
        C.depth: "sensor_msgs/msg/Image",
        C.camera_info: "sensor_msgs/msg/CameraInfo",
        C.tf: "tf2_msgs/msg/TFMessage",
        C.tf_static: "tf2_msgs/msg/TFMessage",
        C.theta: "std_msgs/msg/Float64",
        C.truth_labels: "sensor_msgs/msg/Image",
        C.truth_names: "std_msgs/msg/String",
        C.calibration: "std_msgs/msg/String",
        C.truth_boxes: "std_msgs/msg/String",
        C.truth_times: "std_msgs/msg/Float64",
    }
    assert report["recording"]["messages"] == {t: n for t, (_, n) in summary.topics.items()}
    n_odom, n_img = len(msgs[C.odometry]), len(msgs[C.image])
    assert abs(summary.duration_s - report["duration_s"]) < 0.1
    assert n_img == len(msgs[C.depth]) == len(msgs[C.camera_info]) == len(msgs[C.truth_labels])
    assert len(msgs[C.truth_times]) == n_img
    assert 9 * report["duration_s"] <= n_img <= 11 * report["duration_s"] + 2  # 10 Hz camera
    # 20 Hz odometry, 10 Hz camera (a frame at both ends: one odometry message fewer)
    assert n_odom >= 2 * (n_img - 1) and len(msgs[C.tf]) == n_odom + n_img
    assert n_odom - 5 < len(msgs[C.setpoint]) <= n_odom  # a setpoint once a plan exists
    for topic, items in msgs.items():
        stamps = [t for t, _ in items]
        assert stamps == sorted(stamps), topic
    theta = msgs[C.theta]
    assert len(theta) == 1 and theta[0][1].data == pytest.approx(report["theta_m"], abs=1e-9)
    names = json.loads(msgs[C.truth_names][0][1].data)
    assert "industrial floor fan" in names.values()


@pytest.mark.slow
def test_images_and_camera_info_decode_as_the_camera_saw(recorded) -> None:
    _, _, msgs = recorded
    rgb, depth, info, labels = (
        msgs[t][5][1] for t in (C.image, C.depth, C.camera_info, C.truth_labels)
    )
    assert (rgb.encoding, rgb.height, rgb.width, rgb.step) == ("rgb8", 90, 120, 360)
    assert (depth.encoding, depth.step) == ("32FC1", 480)
    assert labels.encoding == "32SC1"
    d = depth.data.view(np.float32).reshape(90, 120)
    hit = np.isfinite(d)
    assert hit.mean() > 0.5 and d[hit].min() > 0 and d[hit].max() < 200  # metres
    assert np.all(np.isnan(d[~hit]) | (d[~hit] == np.inf))  # REP-117: +inf = no return
    ids = labels.data.view(np.int32).reshape(90, 120)
    assert ids.min() >= 0 and len(np.unique(ids)) > 2
    assert rgb.header.frame_id == depth.header.frame_id == info.header.frame_id == C.camera_frame
    K = info.k.reshape(3, 3)
    assert K[0, 0] > 0 and K[0, 2] == pytest.approx(59.5, abs=1.0) and K[2, 2] == 1.0
    assert _t(rgb.header) == _t(depth.header) == _t(info.header)


@pytest.mark.slow
def test_frames_follow_rep_103_and_105(recorded) -> None:
    _, _, msgs = recorded
    static = msgs[C.tf_static][0][1].transforms[0]
    assert (static.header.frame_id, static.child_frame_id) == (C.map_frame, C.odom_frame)
    np.testing.assert_allclose(_matrix(static.transform), np.eye(4), atol=1e-12)
    odom_by_t = {_t(m.header): m for _, m in msgs[C.odometry]}
    base_tf = {}
    cam_tf = []
    for _, m in msgs[C.tf]:
        tr = m.transforms[0]
        if tr.child_frame_id == C.base_frame:
            assert tr.header.frame_id == C.odom_frame
            base_tf[_t(tr.header)] = _matrix(tr.transform)
        else:
            assert (tr.header.frame_id, tr.child_frame_id) == (C.base_frame, C.camera_frame)
            cam_tf.append((_t(tr.header), _matrix(tr.transform)))
    for t, T_base_cam in cam_tf[::10]:
        T_world_cam = base_tf[t] @ T_base_cam
        # the camera is on a yaw-only gimbal: optical z (forward) level, y (down) = −z up
        np.testing.assert_allclose(T_world_cam[:3, 1], [0.0, 0.0, -1.0], atol=1e-6)
        assert abs(T_world_cam[2, 2]) < 1e-6
        assert abs(T_base_cam[:3, 3]).max() < 0.5  # mounted on the body
    odom = odom_by_t[cam_tf[20][0]]
    assert (odom.header.frame_id, odom.child_frame_id) == (C.odom_frame, C.base_frame)
    np.testing.assert_allclose(_matrix(odom.pose.pose), base_tf[cam_tf[20][0]], atol=1e-9)
    speed = np.linalg.norm([odom.twist.twist.linear.x, odom.twist.twist.linear.y])
    assert 0.3 < speed < 3.0
    assert odom.twist.twist.linear.x > abs(odom.twist.twist.linear.y)  # forward, in base_link


@pytest.mark.slow
def test_setpoints_give_back_the_tracking_error_of_the_run(recorded) -> None:
    _, report, msgs = recorded
    position = {_t(m.header): _matrix(m.pose.pose)[:3, 3] for _, m in msgs[C.odometry]}
    nu = []
    for _, sp in msgs[C.setpoint]:
        t = _t(sp.header)
        x_plan = np.array([sp.pose.position.x, sp.pose.position.y, sp.pose.position.z])
        nu.append((t, position[t], float(np.linalg.norm(position[t] - x_plan))))
    fan = np.asarray(report["encounters"][0]["position_m"][:2])
    near = [v for _, x, v in nu if np.linalg.norm(x[:2] - fan) < 3.0]  # the report's radius
    assert max(near) == pytest.approx(report["first_encounter_peak_nu"], rel=0.02)
    path = sum(np.linalg.norm(b[1] - a[1]) for a, b in itertools.pairwise(nu))
    assert path == pytest.approx(report["path_length_m"], rel=0.03)


def test_a_recording_is_never_overwritten_and_conventions_are_checked(tmp_path) -> None:
    (tmp_path / "bag").mkdir()
    with pytest.raises(FileExistsError, match="never overwritten"):
        MissionRecorder(tmp_path / "bag")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        MissionRecorder(tmp_path / "missing" / "bag")
    with pytest.raises(ValueError, match="also odometry's"):
        RosConventions(setpoint="/odom")
    with pytest.raises(ValueError, match="topic name starting with '/'"):
        RosConventions(image="camera/image")
    with pytest.raises(ValueError, match="camera_frame: a frame id"):
        RosConventions(camera_frame=" ")


def test_messages_refuse_what_they_cannot_encode() -> None:
    m = RosMessages()
    with pytest.raises(ValueError, match="image: \\(H, W, 3\\) uint8"):
        m.image(0.0, np.zeros((4, 4), np.float64), "cam")
    with pytest.raises(ValueError, match="image"):
        m.image(0.0, np.zeros((4, 4, 4), np.uint8), "cam")
    with pytest.raises(ValueError, match="t_s: a finite time"):
        stamp_ns(float("nan"))
    with pytest.raises(ValueError, match="pose_covariance: shape"):
        pose_covariance_6x6(np.eye(2))
    planar = pose_covariance_6x6(np.diag([1.0, 2.0, 3.0]))
    assert planar[0, 0] == 1.0 and planar[1, 1] == 2.0 and planar[5, 5] == 3.0
    assert planar[2, 2] == 0.0 and stamp_ns(1.5) == 1_500_000_000


def test_a_written_bag_reads_back_and_an_unclosed_one_is_finished_on_exit(tmp_path) -> None:
    m = RosMessages()
    with MissionRecorder(tmp_path / "b") as rec:
        rec.mission_start(0.0, calibration(0.05), one_fan_truth())
        rec.write(C.setpoint, m.pose_stamped(0.1, np.zeros(3), "odom"), 0.1)
    summary = read_bag_summary(tmp_path / "b")
    assert summary.topics[C.theta] == ("std_msgs/msg/Float64", 1)
    assert summary.topics[C.truth_names][1] == 1 and summary.storage == "mcap"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_bag_summary(tmp_path / "nope")


@pytest.mark.slow
def test_the_demo_bag_reads_back_into_a_mission_log(recorded) -> None:
    from dfm2.eval.rosbag import read_mission_log

    bag, report, msgs = recorded
    log = read_mission_log(bag)
    assert len(log.frames) == len(msgs[C.image]) and len(log.t_s) == len(msgs[C.odometry])
    assert log.theta_m == pytest.approx(report["theta_m"]) and not log.notes
    assert len(log.truth_labels) == len(log.frames)
    assert "industrial floor fan" in log.truth_names.values()
    cam = np.stack([f.T_world_cam for f in log.frames])
    np.testing.assert_allclose(cam[:, :3, 1], np.tile([0.0, 0.0, -1.0], (len(cam), 1)), atol=1e-6)
    nu = np.linalg.norm(
        log.position_m[np.searchsorted(log.t_s, log.setpoint_t_s)] - log.setpoint_m, axis=1
    )
    assert nu.max() >= report["first_encounter_peak_nu"] * 0.98


@pytest.mark.slow
def test_replaying_the_bag_gives_the_online_runs_events_causes_and_fits(recorded, capsys):
    bag, report, _ = recorded
    capsys.readouterr()
    out = bag.parent / "replay"
    assert main(["replay", str(bag), "--out", str(out), "--json", "--no-figures"]) == 0
    replayed = json.loads(capsys.readouterr().out)
    online, again = report["event_list"], replayed["event_list"]
    assert online and len(again) == len(online)
    fitted = [ev for ev in online if ev["cause"] == "industrial floor fan" and ev["A"]]
    assert fitted and report["library_entries"] >= 1  # an accepted fit, written
    for a, b in zip(online, again, strict=True):
        assert abs(a["onset_s"] - b["onset_s"]) <= 0.05 + 1e-9  # one control step
        assert abs(a["offset_s"] - b["offset_s"]) <= 0.05 + 1e-9
        assert a["cause"] == b["cause"]
        for key in ("length_scale_xy_m", "length_scale_z_m", "A"):
            if a[key] is None:
                assert b[key] is None
            else:
                assert b[key] == pytest.approx(a[key], rel=0.05, abs=0.0), key
    assert replayed["theta_m"] == pytest.approx(report["theta_m"])
    assert replayed["library_entries"] == report["library_entries"]
    assert (out / "library.db").stat().st_size > 0 and (out / "config.json").exists()


@pytest.mark.slow
def test_bench_records_each_trial_as_a_bag_and_never_overwrites(tmp_path, capsys) -> None:
    rec = tmp_path / "bags"
    args = ["bench", "--trials", "1", "--methods", "droan-gl", "--resolution", "64x48"]
    args += ["--workers", "1", "--json", "--record", str(rec)]
    assert main([*args, "--out", str(tmp_path / "run")]) == 0
    trial = read_trials(tmp_path / "run")[0]
    summary = read_bag_summary(rec / "droan-gl" / "trial-000")
    n_odom = summary.topics[C.odometry][1]
    assert summary.topics[C.image][1] > 10 and n_odom >= 2 * summary.topics[C.image][1] - 1
    assert abs(summary.duration_s - trial["arrival_time_s"]) < 0.1
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "run2")]) == 2  # the folder exists now
    assert "never overwritten" in capsys.readouterr().err
