"""Read a robot's log into what dfm2's experience pipeline needs: states, setpoints and
camera frames (the replay side of :mod:`dfm2.eval.rosbag`).

Any bag ``rosbags`` opens: a rosbag2 folder (MCAP or SQLite storage) or ROS 1 ``.bag``
files. Topic names and frame ids come from a :class:`RosConventions` (a TOML topic map,
:func:`load_topic_map`). Images: ``sensor_msgs/msg/Image`` (rgb8, bgr8, rgba8, bgra8,
mono8; depth 32FC1 in metres or 16UC1 in millimetres, 0 = no return) and
``sensor_msgs/msg/CompressedImage`` (JPEG / PNG colour, PNG 16-bit depth). A frame's
camera pose is ``map → odom`` (``tf_static``, identity if absent) ∘ the odometry pose
at the frame's stamp (interpolated: position linearly, attitude by slerp) ∘ ``base →
camera`` (``tf`` nearest in time, or ``tf_static``).

Every problem is a :class:`BagError` that names the topic or the file: a missing
required topic, a message type or image encoding it cannot read, stamps going back
in time, a frame outside the odometry's time span, a truncated or foreign file.
Dropped frames are not errors; gaps longer than three camera periods are listed in
``MissionLog.notes``.
"""

from __future__ import annotations

import io
import json
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from dfm2._parse import loads_json, loads_toml
from dfm2.eval.rosbag.conventions import RosConventions
from dfm2.monitor.buffer import Frame

REQUIRED = ("odometry", "image", "depth", "camera_info")
# colour encoding → (channels, the channels that make R, G, B)
_COLOUR = {  # channels, and which of them (in order) are R, G, B
    "rgb8": (3, slice(0, 3)),
    "bgr8": (3, slice(2, None, -1)),
    "rgba8": (4, slice(0, 3)),
    "bgra8": (4, slice(2, None, -1)),
    "mono8": (1, slice(0, 1)),
}
_OPTIONAL = (
    "setpoint",
    "tf",
    "tf_static",
    "theta",
    "calibration",
    "truth_labels",
    "truth_names",
    "truth_boxes",
    "truth_times",
)


class BagError(ValueError):
    """A log dfm2 cannot read, with what is wrong and where."""


@dataclass
class MissionLog:
    """What a log holds, in dfm2's units and frames (world = the log's ``map``, ENU).

    t_s: (N,) odometry stamps [s]; position_m (N, 3); velocity_mps (N, 3) world frame;
    attitude_rpy_rad (N, 3); angular_velocity_radps (N, 3) body frame; pose_covariance:
    (N, 6, 6) or None when every covariance is zero; setpoint_t_s (M,),
    setpoint_m (M, 3) (M = 0 without a setpoint topic); frames: camera frames in time
    order; theta_m: the recorded θ [m] and calibration: the recorded calibration
    (``Calibration.to_dict()``; None if the log has none); truth_labels: frame time →
    instance ids, truth_names: id → name, truth_boxes: ``{"centers_m", "sizes_m",
    "yaws_rad"}``, truth_times: frame time → the simulator's exact float time
    (simulator logs only); notes: what was odd but readable.
    """

    t_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    velocity_mps: NDArray[np.float64]
    attitude_rpy_rad: NDArray[np.float64]
    angular_velocity_radps: NDArray[np.float64]
    pose_covariance: NDArray[np.float64] | None
    setpoint_t_s: NDArray[np.float64]
    setpoint_m: NDArray[np.float64]
    frames: list[Frame]
    theta_m: float | None = None
    calibration: dict[str, Any] | None = None
    truth_labels: dict[float, NDArray[np.int32]] = field(default_factory=dict)
    truth_names: dict[int, str] = field(default_factory=dict)
    truth_boxes: dict[str, Any] | None = None
    truth_times: dict[float, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def topic_map_presets() -> dict[str, Path]:
    """The packaged topic maps by name (``dfm2``, ``mavros-realsense``)."""
    from importlib import resources

    folder = Path(str(resources.files("dfm2.eval.rosbag") / "presets"))
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}


def load_topic_map(path: str | Path) -> RosConventions:
    """A :class:`RosConventions` from a TOML file of ``key = "value"`` pairs (every key
    a field: ``odometry = "/mavros/local_position/odom"``, ``camera_frame = …``), or a
    packaged preset by name (:func:`topic_map_presets`); unknown keys and non-string
    values are refused by name."""
    p = Path(path)
    presets = topic_map_presets()
    if not p.exists() and str(path) in presets:
        p = presets[str(path)]
    elif not p.exists():
        raise BagError(
            f"--topics: no file {p} and no preset of that name; presets: {sorted(presets)}"
        )
    try:
        doc = loads_toml(p.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise BagError(f"--topics: cannot read {p}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise BagError(f"--topics: {p} is not valid TOML: {exc}") from None
    known = {f.name for f in fields(RosConventions)}
    table = doc.get("topics", doc)
    unknown = sorted(set(table) - known)
    if unknown:
        raise BagError(f"--topics: unknown key(s) {unknown} in {p}; known: {sorted(known)}")
    bad = [k for k, v in table.items() if not isinstance(v, str)]
    if bad:
        raise BagError(f"--topics: {bad} in {p} must be strings")
    try:
        return RosConventions(**table)
    except ValueError as exc:
        raise BagError(f"--topics: {p}: {exc}") from None


def _t(header: Any) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _xyz(v: Any) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _matrix(position: Any, q: Any) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = [position.x, position.y, position.z]
    return T


def decode_image(msg: Any, topic: str, depth: bool) -> NDArray[Any]:
    """(H, W, 3) uint8 colour or (H, W) float32 depth [m] of an Image or
    CompressedImage message."""
    if hasattr(msg, "encoding"):
        enc, H, W = msg.encoding, int(msg.height), int(msg.width)
        data = np.asarray(msg.data, dtype=np.uint8)
        if depth and enc in ("32FC1", "16UC1", "mono16"):
            dtype = np.dtype(np.float32 if enc == "32FC1" else np.uint16)
            dtype = dtype.newbyteorder(">" if msg.is_bigendian else "<")
            rows = data.reshape(H, int(msg.step))[:, : W * dtype.itemsize]
            # one copy (astype), not two: a fresh image costs its page faults
            img = np.ascontiguousarray(rows).view(dtype).reshape(H, W).astype(np.float32)
            return img if enc == "32FC1" else _millimetres(img)
        if not depth and enc in _COLOUR:
            ch, rgb = _COLOUR[enc]
            img = data.reshape(H, int(msg.step))[:, : W * ch].reshape(H, W, ch)[:, :, rgb]
            # a copy, never a view of the message; by slices (a fancy index is slower)
            return np.repeat(img, 3, axis=2) if ch == 1 else np.array(img, order="C")
        kind = "depth (32FC1, 16UC1)" if depth else f"colour ({', '.join(_COLOUR)})"
        raise BagError(f"{topic}: image encoding {enc!r} is not a {kind} encoding dfm2 reads")
    from PIL import Image, UnidentifiedImageError

    try:
        img = Image.open(io.BytesIO(bytes(np.asarray(msg.data, dtype=np.uint8))))
        img.load()
    except (UnidentifiedImageError, OSError) as exc:
        raise BagError(
            f"{topic}: compressed image format {msg.format!r} unreadable: {exc}"
        ) from None
    if depth:
        if img.mode not in ("I;16", "I"):
            raise BagError(f"{topic}: compressed depth must be 16-bit PNG, got mode {img.mode}")
        return _millimetres(np.asarray(img, dtype=np.float32))
    return np.asarray(img.convert("RGB"), dtype=np.uint8)


def _millimetres(img: NDArray[np.float32]) -> NDArray[np.float32]:
    out = img / np.float32(1000.0)
    out[img == 0] = np.nan  # 16UC1 drivers write 0 for "no return"
    return out


def _check_order(stamps: list[float], topic: str) -> None:
    back = np.flatnonzero(np.diff(stamps) < 0)
    if back.size:
        i = int(back[0])
        raise BagError(
            f"{topic}: header stamps go back in time at message {i + 1} "
            f"({stamps[i]:.6f} s → {stamps[i + 1]:.6f} s); dfm2 needs them in order"
        )


def read_mission_log(path: str | Path, conventions: RosConventions | None = None) -> MissionLog:
    """Read a bag (module docstring); ``conventions``: its topics and frames."""
    from rosbags.highlevel import AnyReader

    c = RosConventions() if conventions is None else conventions
    p = Path(path)
    if not p.exists():
        raise BagError(f"bag: {p} does not exist")
    wanted = {getattr(c, k): k for k in (*REQUIRED, *_OPTIONAL)}
    raw: dict[str, list[Any]] = {k: [] for k in wanted.values()}
    try:
        with AnyReader([p]) as reader:
            present = {conn.topic for conn in reader.connections}
            missing = [f"{k} ({getattr(c, k)})" for k in REQUIRED if getattr(c, k) not in present]
            if missing:
                raise BagError(
                    f"bag {p}: required topic(s) {', '.join(missing)} not in the bag; its "
                    f"topics: {sorted(present)} — map them with a --topics file"
                )
            conns = [x for x in reader.connections if x.topic in wanted]
            for conn, t_ns, data in reader.messages(connections=conns):
                msg = reader.deserialize(data, conn.msgtype)
                key = wanted[conn.topic]
                raw[key].append((t_ns, msg) if key == "truth_times" else msg)
    except BagError:
        raise
    except Exception as exc:  # rosbags, mcap and zstd raise many kinds on a broken file
        raise BagError(
            f"bag {p}: unreadable ({type(exc).__name__}: {exc}) — truncated, or not a bag"
        ) from None
    return _assemble(raw, c)


def _assemble(raw: dict[str, list[Any]], c: RosConventions) -> MissionLog:
    odom = raw["odometry"]
    t = [_t(m.header) for m in odom]
    _check_order(t, c.odometry)
    T_odom_base = np.stack([_matrix(m.pose.pose.position, m.pose.pose.orientation) for m in odom])
    T_map_odom = _static(raw["tf_static"], c.map_frame, c.odom_frame)
    if T_map_odom is None:
        T_map_odom = np.eye(4)
    T_world_base = T_map_odom @ T_odom_base
    R = T_world_base[:, :3, :3]
    v_body = np.array([_xyz(m.twist.twist.linear) for m in odom])
    w_body = np.array([_xyz(m.twist.twist.angular) for m in odom])
    cov = np.stack([np.asarray(m.pose.covariance, float).reshape(6, 6) for m in odom])
    t_s = np.asarray(t)
    sp = raw["setpoint"]
    sp_t = [_t(m.header) for m in sp]
    _check_order(sp_t, c.setpoint)
    sp_m = np.array([_xyz(m.pose.position) for m in sp])
    if sp:
        sp_m = (T_map_odom[:3, :3] @ sp_m.T).T + T_map_odom[:3, 3]
    log = MissionLog(
        t_s=t_s,
        position_m=T_world_base[:, :3, 3],
        velocity_mps=np.einsum("nij,nj->ni", R, v_body),
        attitude_rpy_rad=Rotation.from_matrix(R).as_euler("xyz"),
        angular_velocity_radps=w_body,
        pose_covariance=None if not np.any(cov) else cov,
        setpoint_t_s=np.asarray(sp_t, dtype=float),
        setpoint_m=sp_m.reshape(-1, 3),
        frames=[],
        theta_m=float(raw["theta"][-1].data) if raw["theta"] else None,
    )
    log.frames = _frames(raw, c, log, T_world_base)
    for m in raw["truth_labels"]:
        ids = np.asarray(m.data, np.uint8).view(np.int32)
        log.truth_labels[_t(m.header)] = ids.reshape(int(m.height), int(m.width))
    if raw["truth_names"]:
        log.truth_names = {int(k): v for k, v in _json(raw, "truth_names", c).items()}
    if raw["truth_boxes"]:
        log.truth_boxes = _json(raw, "truth_boxes", c)
    if raw["calibration"]:
        log.calibration = _json(raw, "calibration", c)
    for t_ns, m in raw["truth_times"]:
        sec, nanosec = divmod(int(t_ns), 10**9)
        log.truth_times[float(sec) + 1e-9 * float(nanosec)] = float(m.data)
    return log


def _json(raw: dict[str, list[Any]], key: str, c: RosConventions) -> dict[str, Any]:
    """The JSON object of the last String message of a topic."""
    try:
        value = loads_json(raw[key][-1].data)
    except json.JSONDecodeError as exc:
        raise BagError(f"{getattr(c, key)}: not JSON ({exc})") from None
    if not isinstance(value, dict):
        raise BagError(f"{getattr(c, key)}: expected a JSON object, got {type(value).__name__}")
    return value


def _static(messages: list[Any], parent: str, child: str) -> NDArray[np.float64] | None:
    """The last ``parent → child`` transform in TF messages (child-to-parent (4, 4))."""
    found = None
    for m in messages:
        for tr in m.transforms:
            if tr.header.frame_id == parent and tr.child_frame_id == child:
                found = _matrix(tr.transform.translation, tr.transform.rotation)
    return found


def _static_chain(messages: list[Any], parent: str, child: str) -> NDArray[np.float64] | None:
    """``parent → child`` composed along the static TF tree (child-to-parent (4, 4)),
    e.g. base_link → camera_link → camera_color_optical_frame; None if not connected."""
    up: dict[str, tuple[str, NDArray[np.float64]]] = {}
    for m in messages:
        for tr in m.transforms:
            T = _matrix(tr.transform.translation, tr.transform.rotation)
            up[tr.child_frame_id] = (tr.header.frame_id, T)
    T, frame = np.eye(4), child
    for _ in range(len(up) + 1):
        if frame == parent:
            return T
        if frame not in up:
            return None
        frame, T_step = up[frame][0], up[frame][1]
        T = T_step @ T
    return None  # a cycle


def _transforms(messages: list[Any], parent: str, child: str) -> tuple[NDArray, NDArray]:
    """Stamps (K,) and child-to-parent poses (K, 4, 4) of ``parent → child`` in ``tf``."""
    ts, Ts = [], []
    for m in messages:
        for tr in m.transforms:
            if tr.header.frame_id == parent and tr.child_frame_id == child:
                ts.append(_t(tr.header))
                Ts.append(_matrix(tr.transform.translation, tr.transform.rotation))
    return np.asarray(ts, dtype=float), np.asarray(Ts).reshape(-1, 4, 4)


def _pose_at(t: NDArray[np.float64], T: NDArray[np.float64], at: float, topic: str) -> NDArray:
    """Pose (4, 4) interpolated at ``at`` from poses ``T`` (N, 4, 4) stamped ``t`` (N,)."""
    if not t[0] - 1e-6 <= at <= t[-1] + 1e-6:
        raise BagError(
            f"{topic}: a camera frame at {at:.3f} s lies outside the odometry's "
            f"{t[0]:.3f}–{t[-1]:.3f} s; dfm2 cannot place it"
        )
    k = int(np.searchsorted(t, at))
    if k < len(t) and abs(t[k] - at) < 1e-9:
        return T[k]
    k = min(max(k, 1), len(t) - 1)
    a = (at - t[k - 1]) / max(t[k] - t[k - 1], 1e-12)
    out = np.eye(4)
    out[:3, 3] = (1 - a) * T[k - 1, :3, 3] + a * T[k, :3, 3]
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(T[k - 1 : k + 1, :3, :3]))
    out[:3, :3] = slerp([min(max(a, 0.0), 1.0)]).as_matrix()[0]
    return out


def _nearest(stamps: NDArray[np.float64], at: float) -> int:
    k = int(np.searchsorted(stamps, at))
    if k == 0:
        return 0
    if k == len(stamps):
        return k - 1
    return k if stamps[k] - at < at - stamps[k - 1] else k - 1


def _frames(
    raw: dict[str, list[Any]], c: RosConventions, log: MissionLog, T_world_base: NDArray
) -> list[Frame]:
    images, depths, infos = raw["image"], raw["depth"], raw["camera_info"]
    t_img = [_t(m.header) for m in images]
    t_dep = [_t(m.header) for m in depths]
    t_info = [_t(m.header) for m in infos]
    for stamps, topic in ((t_img, c.image), (t_dep, c.depth), (t_info, c.camera_info)):
        _check_order(stamps, topic)
    if not images:
        raise BagError(f"{c.image}: no camera frames in the bag")
    period = float(np.median(np.diff(t_img))) if len(t_img) > 1 else 0.1
    gaps = np.flatnonzero(np.diff(t_img) > 3 * period)
    for g in gaps[:10]:
        gap_s = t_img[g + 1] - t_img[g]
        log.notes.append(f"{c.image}: {gap_s:.2f} s without frames after {t_img[g]:.2f} s")
    cam_t, cam_T = _transforms(raw["tf"], c.base_frame, c.camera_frame)
    static_cam = _static_chain(raw["tf_static"], c.base_frame, c.camera_frame)
    if not len(cam_t) and static_cam is None:
        raise BagError(
            f"{c.tf}: no transform {c.base_frame} → {c.camera_frame} on {c.tf} or "
            f"{c.tf_static}; dfm2 needs the camera's extrinsics"
        )
    td, ti = np.asarray(t_dep), np.asarray(t_info)
    frames = []
    for k, msg in enumerate(images):
        t = t_img[k]
        if not len(td) or abs(td[j := _nearest(td, t)] - t) > 0.5 * period:
            log.notes.append(f"{c.depth}: no depth image within half a period of {t:.3f} s")
            continue
        info = infos[_nearest(ti, t)] if len(ti) else None
        if info is None:
            raise BagError(f"{c.camera_info}: no camera info in the bag")
        rgb = decode_image(msg, c.image, depth=False)
        depth = decode_image(depths[j], c.depth, depth=True)
        if depth.shape != rgb.shape[:2]:
            raise BagError(
                f"{c.depth}: depth {depth.shape} and colour {rgb.shape[:2]} differ in size at "
                f"{t:.3f} s; dfm2 needs depth registered to the colour image"
            )
        K = np.asarray(info.k, dtype=float).reshape(3, 3)
        T_base_cam = cam_T[_nearest(cam_t, t)] if len(cam_t) else static_cam
        T_wb = _pose_at(log.t_s, T_world_base, t, c.odometry)
        frames.append(Frame(t, rgb, depth, K, T_wb @ T_base_cam))
    return frames
