"""Reading a log back (`dfm2.eval.rosbag.read_mission_log`): a recorded mission gives
back its states, setpoints and frames; renamed topics work through a topic map; a
missing topic, stamps going back, an unknown encoding, a truncated file give errors
that name the topic or the file; dropped frames are noted, not fatal."""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import numpy as np
import pytest
from bag_helpers import calibration, one_fan_truth
from PIL import Image
from rosbags.rosbag2 import StoragePlugin, Writer

from dfm2.eval.rosbag import (
    BagError,
    MissionRecorder,
    RosConventions,
    load_topic_map,
    read_mission_log,
)
from dfm2.eval.rosbag.messages import RosMessages, base_pose
from dfm2.monitor.buffer import Frame
from dfm2.types import Observation, RobotState

H, W = 12, 16
K = np.array([[20.0, 0.0, 7.5], [0.0, 20.0, 5.5], [0.0, 0.0, 1.0]])
R_BASE_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # RDF in FLU


def _observations(n: int = 12, every: int = 2, seed: int = 1) -> list[Observation]:
    """A short synthetic flight: a frame every ``every`` control steps (20 Hz)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = 0.05 * k
        state = RobotState(
            position_m=np.array([1.0 + 0.1 * k, 2.0, 1.5]),
            velocity_mps=np.array([2.0, 0.1, 0.0]),
            attitude_rpy_rad=np.array([0.02, -0.03, 0.1 + 0.01 * k]),
            angular_velocity_radps=np.array([0.0, 0.0, 0.2]),
        )
        frame = None
        if k % every == 0:
            T_base_cam = np.eye(4)
            T_base_cam[:3, :3], T_base_cam[:3, 3] = R_BASE_CAM, [0.1, 0.0, -0.05]
            depth = rng.uniform(0.5, 8.0, (H, W)).astype(np.float32)
            depth[0, :3] = np.inf
            rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
            frame = Frame(t, rgb, depth, K.copy(), base_pose(state) @ T_base_cam)
        out.append(Observation(t, state, frame))
    return out


def _record(path: Path, obs: list[Observation], conventions: RosConventions | None = None):
    with MissionRecorder(path, conventions) as rec:
        rec.mission_start(0.0, calibration(0.07), one_fan_truth())
        for k, o in enumerate(obs):
            rec.observation(o, None if k == 0 else o.state.position_m + [0.0, 0.05, 0.0])
    return path


def test_a_recorded_log_reads_back_what_was_recorded(tmp_path) -> None:
    obs = _observations()
    log = read_mission_log(_record(tmp_path / "bag", obs))
    np.testing.assert_allclose(log.t_s, [o.t_s for o in obs], atol=1e-9)
    np.testing.assert_allclose(log.position_m, [o.state.position_m for o in obs], atol=1e-12)
    np.testing.assert_allclose(log.velocity_mps, [o.state.velocity_mps for o in obs], atol=1e-9)
    np.testing.assert_allclose(
        log.attitude_rpy_rad, [o.state.attitude_rpy_rad for o in obs], atol=1e-9
    )
    assert log.pose_covariance is None and log.theta_m == pytest.approx(0.07)
    assert log.calibration["threshold"] == pytest.approx(0.07)
    assert log.calibration["n_samples"] == 100 and log.truth_names == {2: "floor fan"}
    assert log.truth_boxes["centers_m"] == [[1.0, 2.0, 0.5]]
    assert len(log.setpoint_t_s) == len(obs) - 1
    np.testing.assert_allclose(log.setpoint_m[0], obs[1].state.position_m + [0, 0.05, 0])
    frames = [o.frame for o in obs if o.frame is not None]
    assert len(log.frames) == len(frames) and not log.notes
    for got, want in zip(log.frames, frames, strict=True):
        assert got.t_s == pytest.approx(want.t_s, abs=1e-9)
        np.testing.assert_array_equal(got.rgb, want.rgb)
        np.testing.assert_array_equal(got.depth_m, want.depth_m)  # +inf kept
        np.testing.assert_array_equal(got.K, want.K)
        np.testing.assert_allclose(got.T_world_cam, want.T_world_cam, atol=1e-9)


def test_renamed_topics_read_through_a_topic_map(tmp_path) -> None:
    mavros = RosConventions(
        odometry="/mavros/local_position/odom",
        setpoint="/mavros/setpoint_position/local",
        image="/camera/color/image_raw",
        depth="/camera/aligned_depth_to_color/image_raw",
        camera_frame="camera_color_optical_frame",
    )
    bag = _record(tmp_path / "bag", _observations(), mavros)
    topics = tmp_path / "px4.toml"
    topics.write_text(
        '[topics]\nodometry = "/mavros/local_position/odom"\n'
        'setpoint = "/mavros/setpoint_position/local"\n'
        'depth = "/camera/aligned_depth_to_color/image_raw"\n'
    )
    log = read_mission_log(bag, load_topic_map(topics))
    assert len(log.frames) == 6 and len(log.setpoint_t_s) == 11
    with pytest.raises(BagError, match=r"odometry \(/odom\).*--topics"):
        read_mission_log(bag)  # the default names are not in this bag


def test_topic_maps_are_checked_by_key(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('odometery = "/odom"\n')
    with pytest.raises(BagError, match=r"unknown key\(s\) \['odometery'\]"):
        load_topic_map(bad)
    bad.write_text("odometry = 3\n")
    with pytest.raises(BagError, match="must be strings"):
        load_topic_map(bad)
    bad.write_text('odometry = "/odom"\nsetpoint = "/odom"\n')
    with pytest.raises(BagError, match="also odometry's"):
        load_topic_map(bad)
    bad.write_text("odometry = \n")
    with pytest.raises(BagError, match="not valid TOML"):
        load_topic_map(bad)


def _raw_bag(path: Path, messages: list[tuple[str, object, float]]) -> Path:
    """A bag of exactly ``messages`` (topic, message, bag time [s])."""
    m = RosMessages()
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns: dict[str, object] = {}
    for topic, msg, t in messages:
        if topic not in conns:
            conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=m.store)
        writer.write(conns[topic], round(t * 1e9), m.serialize(msg))
    writer.close()
    return path


def _base_messages(m: RosMessages, obs: list[Observation], image=None, depth=None):
    c = RosConventions()
    out = []
    for o in obs:
        out.append((c.odometry, m.odometry(o.t_s, o.state, "odom", "base_link"), o.t_s))
        if o.frame is None:
            continue
        f, t = o.frame, o.frame.t_s
        T_bc = np.linalg.solve(base_pose(o.state), f.T_world_cam)
        out.append((c.tf, m.transforms([(t, "base_link", c.camera_frame, T_bc)]), t))
        out.append((c.image, image(t) if image else m.image(t, f.rgb, c.camera_frame), t))
        out.append((c.depth, depth(t) if depth else m.image(t, f.depth_m, c.camera_frame), t))
        out.append((c.camera_info, m.camera_info(t, f.K, (H, W), c.camera_frame), t))
    return out


def test_stamps_going_back_in_time_are_refused_by_topic(tmp_path) -> None:
    m, obs = RosMessages(), _observations()
    msgs = _base_messages(m, obs)
    odom = [x for x in msgs if x[0] == "/odom"]
    swapped = (odom[3][0], m.odometry(obs[1].t_s, obs[1].state, "odom", "base_link"), odom[3][2])
    msgs[msgs.index(odom[3])] = swapped  # a header stamp older than the one before
    with pytest.raises(BagError, match=r"/odom: header stamps go back in time at message 3"):
        read_mission_log(_raw_bag(tmp_path / "bag", msgs))


def test_dropped_frames_are_noted_and_the_rest_read(tmp_path) -> None:
    m, obs = RosMessages(), _observations(n=30)
    msgs = [x for x in _base_messages(m, obs) if not (0.45 < x[2] < 1.05 and x[0] != "/odom")]
    log = read_mission_log(_raw_bag(tmp_path / "bag", msgs))
    assert len(log.frames) == 15 - 6
    assert any("without frames after" in n for n in log.notes), log.notes


def test_unknown_encodings_and_missing_extrinsics_name_the_topic(tmp_path) -> None:
    m, obs = RosMessages(), _observations()
    c = RosConventions()

    def yuv(t: float):
        img = m.image(t, np.zeros((H, W, 3), np.uint8), c.camera_frame)
        img.encoding = "yuv422"
        return img

    with pytest.raises(BagError, match=r"/camera/color/image_raw: image encoding 'yuv422'"):
        read_mission_log(_raw_bag(tmp_path / "a", _base_messages(m, obs, image=yuv)))
    no_tf = [x for x in _base_messages(m, obs) if x[0] != "/tf"]
    with pytest.raises(BagError, match="no transform base_link → camera_color_optical_frame"):
        read_mission_log(_raw_bag(tmp_path / "b", no_tf))


@pytest.mark.parametrize(
    ("encoding", "channels"),
    [("rgb8", [0, 1, 2]), ("bgr8", [2, 1, 0]), ("rgba8", [0, 1, 2, 1]), ("bgra8", [2, 1, 0, 1])],
)
def test_every_colour_encoding_decodes_to_rgb_as_a_copy(encoding, channels) -> None:
    from types import SimpleNamespace

    from dfm2.eval.rosbag.read import decode_image

    rgb = np.random.default_rng(4).integers(0, 256, (H, W, 3), dtype=np.uint8)
    rows = rgb[:, :, channels].reshape(H, -1)  # the channels in the encoding's order
    padded = np.zeros((H, rows.shape[1] + 5), np.uint8)  # a driver may pad each row
    padded[:, : rows.shape[1]] = rows
    msg = SimpleNamespace(encoding=encoding, height=H, width=W, step=padded.shape[1])
    msg.data = padded.reshape(-1)
    got = decode_image(msg, "/camera/color/image_raw", depth=False)
    assert got.dtype == np.uint8 and got.flags.c_contiguous and got.flags.owndata
    assert np.array_equal(got, rgb)
    mono = SimpleNamespace(encoding="mono8", height=H, width=W, step=W, data=rgb[:, :, 1].ravel())
    grey = decode_image(mono, "/camera/color/image_raw", depth=False)
    assert grey.shape == (H, W, 3) and np.array_equal(grey, np.repeat(rgb[:, :, 1:2], 3, 2))


def test_millimetre_depth_bgr_and_compressed_images_decode(tmp_path) -> None:
    m, obs = RosMessages(), _observations()
    c = RosConventions()
    mm = np.full((H, W), 1500, np.uint16)
    mm[0, 0] = 0  # a driver's "no return"

    def depth16(t: float):
        msg = m.image(t, np.zeros((H, W), np.float32), c.camera_frame)
        msg.encoding, msg.step, msg.data = "16UC1", 2 * W, mm.view(np.uint8).reshape(-1)
        return msg

    def png(t: float):
        buf = io.BytesIO()
        Image.fromarray(np.full((H, W, 3), (10, 20, 30), np.uint8)).save(buf, format="PNG")
        return m.types["sensor_msgs/msg/CompressedImage"](
            header=m.header(t, c.camera_frame),
            format="png",
            data=np.frombuffer(buf.getvalue(), np.uint8),
        )

    log = read_mission_log(_raw_bag(tmp_path / "a", _base_messages(m, obs, png, depth16)))
    d = log.frames[0].depth_m
    assert np.isnan(d[0, 0]) and d[1, 1] == pytest.approx(1.5)
    assert tuple(log.frames[0].rgb[3, 3]) == (10, 20, 30)


def test_a_truncated_or_missing_bag_names_the_file(tmp_path) -> None:
    bag = _record(tmp_path / "bag", _observations())
    cut = tmp_path / "cut"
    shutil.copytree(bag, cut)
    mcap = next(cut.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    with pytest.raises(BagError, match=r"bag .*cut: unreadable .* truncated"):
        read_mission_log(cut)
    with pytest.raises(BagError, match="does not exist"):
        read_mission_log(tmp_path / "nope")


def test_replay_needs_a_calibration_and_the_simulators_truth_for_its_model(tmp_path) -> None:
    from dfm2.agent import method_config
    from dfm2.eval.rosbag import read_mission_log
    from dfm2.eval.rosbag.replay import log_calibration, replay_log

    log = read_mission_log(_record(tmp_path / "bag", _observations()))
    log.calibration = None
    with pytest.raises(BagError, match="records no calibration: give a threshold"):
        log_calibration(log)
    assert log_calibration(log, theta_m=0.1).threshold == 0.1
    with pytest.raises(ValueError, match="--theta: a threshold > 0"):
        log_calibration(log, theta_m=-1.0)
    log.truth_labels = {}
    with pytest.raises(BagError, match="replays a simulator log only"):
        replay_log(log, method_config("dfm2"), log_calibration(log, theta_m=0.1))
    geometry = replay_log(log, method_config("droan-gl"), log_calibration(log, theta_m=0.01))
    assert geometry.theta_m == 0.01 and len(geometry.nu_m) == len(log.t_s)
    np.testing.assert_allclose(geometry.nu_m[1:], 0.05, atol=1e-9)  # the 5 cm setpoint offset
    # as a flown mission's agent, it acts on every sample but the one that ends the log
    assert geometry.summary["timings"]["steps"] == len(log.t_s) - 1


def test_a_mavros_realsense_log_reads_through_the_preset_and_a_static_tf_chain(tmp_path):
    m, obs = RosMessages(), _observations()
    c = load_topic_map("mavros-realsense")
    assert c.odometry == "/mavros/local_position/odom" and c.image.startswith("/camera/camera/")
    T_base_link = np.eye(4)
    T_base_link[:3, 3] = [0.1, 0.0, -0.05]  # base_link → camera_link: where it is mounted
    T_link_optical = np.eye(4)
    T_link_optical[:3, :3] = R_BASE_CAM  # camera_link (FLU) → optical (RDF)
    chain = [
        (0.0, "base_link", "camera_link", T_base_link),
        (0.0, "camera_link", c.camera_frame, T_link_optical),
    ]
    msgs = [("/tf_static", m.transforms(chain), 0.0)]
    topic = {
        "/odom": c.odometry,
        "/camera/color/image_raw": c.image,
        "/camera/depth/image_raw": c.depth,
        "/camera/color/camera_info": c.camera_info,
    }
    for x in _base_messages(m, obs):
        if x[0] != "/tf":
            msgs.append((topic[x[0]], x[1], x[2]))
    log = read_mission_log(_raw_bag(tmp_path / "bag", msgs), c)
    want = [o.frame for o in obs if o.frame is not None]
    for got, w in zip(log.frames, want, strict=True):
        np.testing.assert_allclose(got.T_world_cam, w.T_world_cam, atol=1e-9)
    with pytest.raises(
        BagError, match="no preset of that name; presets: \\['dfm2', 'mavros-realsense'\\]"
    ):
        load_topic_map("px5")


def _bad_bag(kind: str, path: Path) -> Path:
    """A bag spoiled one way: truncated, stamps back in time, an unknown image
    encoding, or a required topic (the camera extrinsics on /tf) missing."""
    m, obs = RosMessages(), _observations()
    if kind == "truncated":
        bag = _record(path, obs)
        mcap = next(bag.glob("*.mcap"))
        mcap.write_bytes(mcap.read_bytes()[:-200])
        return bag
    msgs = _base_messages(m, obs)
    if kind == "stamps back in time":
        odom = [x for x in msgs if x[0] == "/odom"]
        old = m.odometry(obs[1].t_s, obs[1].state, "odom", "base_link")
        msgs[msgs.index(odom[3])] = (odom[3][0], old, odom[3][2])
    elif kind == "unknown encoding":
        for i, (topic, msg, t) in enumerate(msgs):
            if topic == RosConventions().image:
                msg.encoding = "yuv422"
                msgs[i] = (topic, msg, t)
    else:
        msgs = [x for x in msgs if x[0] != "/tf"]
    return _raw_bag(path, msgs)


@pytest.mark.parametrize(
    ("kind", "said"),
    [
        ("truncated", "unreadable"),
        ("stamps back in time", "/odom: header stamps go back in time"),
        ("unknown encoding", "image encoding 'yuv422'"),
        ("missing topic", "no transform base_link"),
    ],
)
def test_a_bad_bag_leaves_the_library_it_was_to_write_untouched(
    tmp_path, capsys, kind: str, said: str
) -> None:
    from dfm2.cli import main
    from dfm2.library import DangerLibrary, SqliteLibraryStore
    from dfm2.perception.text import MINILM_DIM, MINILM_MODEL_NAME

    bag = _bad_bag(kind, tmp_path / "bag")
    lib, space = tmp_path / "lib.db", (f"sim-appearance/{MINILM_MODEL_NAME}", MINILM_DIM)
    DangerLibrary(*space, SqliteLibraryStore(lib, *space)).close()
    before = lib.read_bytes()
    code = main(["replay", str(bag), "--library", str(lib), "--out", str(tmp_path / "run")])
    assert code == 2 and said in capsys.readouterr().err
    assert lib.read_bytes() == before
