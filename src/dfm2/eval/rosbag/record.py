"""Write a mission as it is flown: a rosbag2 folder with MCAP storage.

One control step gives an odometry message, the setpoint the agent tracked and the
``odom → base_link`` transform; a camera frame adds colour, depth, camera info and
the ``base_link → camera`` transform (the drone's camera is on a yaw-only gimbal, so
it moves against the body: it is on ``/tf``, not ``/tf_static``). Everything is
stamped with the simulator's clock. The simulator's instance-id image of each frame
goes on ``truth_labels`` for scoring only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dfm2.eval.rosbag.conventions import RosConventions
from dfm2.eval.rosbag.messages import RosMessages, base_pose, stamp_ns
from dfm2.types import Observation

if TYPE_CHECKING:
    from dfm2.agent.base import Agent
    from dfm2.monitor import Calibration
    from dfm2.sim.core.truth import SceneTruth

_INSTALL = "recording ROS 2 bags needs the 'rosbags' package: pip install 'dfm2[ros]'"


def _rosbag2() -> Any:
    try:
        import rosbags.rosbag2 as rosbag2
    except ImportError as exc:  # pragma: no cover - the ros extra is installed in CI
        raise ImportError(_INSTALL) from exc
    return rosbag2


class MissionRecorder:
    """A rosbag2 (MCAP) being written; use as a context manager.

    Parameters
    ----------
    path: the bag folder to create (must not exist: a recording is never overwritten).
    conventions: topic names and frame ids (default :class:`RosConventions`).
    """

    def __init__(self, path: str | Path, conventions: RosConventions | None = None) -> None:
        self.path = Path(path)
        self.conventions = RosConventions() if conventions is None else conventions
        if self.path.exists():
            raise FileExistsError(
                f"--record: {self.path} exists; a recording is never overwritten, choose a new path"
            )
        if not self.path.parent.is_dir():
            raise FileNotFoundError(f"--record: folder {self.path.parent} does not exist")
        rosbag2 = _rosbag2()
        self.messages = RosMessages()
        self._writer = rosbag2.Writer(
            self.path, version=9, storage_plugin=rosbag2.StoragePlugin.MCAP
        )
        self._writer.open()
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._last_ns: int | None = None
        self._static_written = False

    # ------------------------------------------------------------------ writing
    def write(self, topic: str, msg: Any, t_s: float) -> None:
        """Write one message on ``topic`` at ``t_s`` [s] (the bag's receive time)."""
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(
                topic, msg.__msgtype__, typestore=self.messages.store
            )
            self._connections[topic] = conn
        ns = stamp_ns(t_s)
        self._writer.write(conn, ns, self.messages.serialize(msg))
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self._last_ns = ns if self._last_ns is None else max(self._last_ns, ns)

    def mission_start(
        self, t_s: float, calibration: Calibration | None, truth: SceneTruth | None = None
    ) -> None:
        """The once-per-mission messages: ``map → odom`` (identity) on ``tf_static``,
        the calibration (θ, and all of it as JSON) when there is one, and the truth's
        label names and boxes when given."""
        c, m = self.conventions, self.messages
        if not self._static_written:
            identity = m.transforms([(t_s, c.map_frame, c.odom_frame, np.eye(4))])
            self.write(c.tf_static, identity, t_s)
            self._static_written = True
        if calibration is not None:
            self.write(c.theta, m.float64(calibration.threshold), t_s)
            self.write(c.calibration, m.json_string(calibration.to_dict()), t_s)
        if truth is not None:
            names = {str(int(k)): str(v) for k, v in truth.label_names.items()}
            self.write(c.truth_names, m.json_string(names), t_s)
            b = truth.boxes
            boxes = {
                "centers_m": b.centers_m.tolist(),
                "sizes_m": b.sizes_m.tolist(),
                "yaws_rad": b.yaws_rad.tolist(),
            }  # box b is instance id b + 2
            self.write(c.truth_boxes, m.json_string(boxes), t_s)

    def observation(self, obs: Observation, setpoint_m: NDArray[np.float64] | None) -> None:
        """One control step: odometry, the setpoint (when the agent has a plan) and
        ``odom → base_link``; plus the camera's messages when ``obs`` has a frame."""
        c, m = self.conventions, self.messages
        t = float(obs.t_s)
        T_world_base = base_pose(obs.state)
        self.write(c.odometry, m.odometry(t, obs.state, c.odom_frame, c.base_frame), t)
        self.write(c.tf, m.transforms([(t, c.odom_frame, c.base_frame, T_world_base)]), t)
        if setpoint_m is not None:
            self.write(c.setpoint, m.pose_stamped(t, setpoint_m, c.odom_frame), t)
        frame = obs.frame
        if frame is None:
            return
        tf = float(frame.t_s)
        T_base_cam = np.linalg.solve(T_world_base, np.asarray(frame.T_world_cam, float))
        self.write(c.tf, m.transforms([(tf, c.base_frame, c.camera_frame, T_base_cam)]), tf)
        self.write(c.image, m.image(tf, frame.rgb, c.camera_frame), tf)
        depth = np.asarray(frame.depth_m, dtype=np.float32)
        self.write(c.depth, m.image(tf, depth, c.camera_frame), tf)
        info = m.camera_info(tf, frame.K, frame.rgb.shape[:2], c.camera_frame)
        self.write(c.camera_info, info, tf)

    def truth_labels(self, t_s: float, labels: NDArray[np.integer]) -> None:
        """The simulator's (H, W) instance-id image of the frame at ``t_s``."""
        c = self.conventions
        ids = np.asarray(labels).astype(np.int32, copy=False)
        self.write(c.truth_labels, self.messages.image(t_s, ids, c.camera_frame), t_s)
        self.write(c.truth_times, self.messages.float64(t_s), t_s)

    def step_hook(self, truth: SceneTruth | None = None) -> Callable[[Observation, Agent], None]:
        """A mission's ``on_step(obs, agent)``: the first call writes the
        once-per-mission messages (``agent.calibration``), every call the
        step's observation and the agent's setpoint; ``truth`` (the world's
        :class:`SceneTruth`): also each frame's instance ids and the label names."""
        started = False

        def on_step(obs: Observation, agent: Agent) -> None:
            nonlocal started
            if not started:
                self.mission_start(obs.t_s, getattr(agent, "calibration", None), truth)
                started = True
            self.observation(obs, agent.planned_position_m)
            if truth is not None and obs.frame is not None:
                self.truth_labels(obs.frame.t_s, truth.labels_at(obs.frame.t_s))

        return on_step

    # ------------------------------------------------------------------ closing
    def close(self) -> None:
        """Finish the bag (writes its metadata); idempotent."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> MissionRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class BagSummary:
    """What a bag holds: topic → (message type, count); duration [s]."""

    topics: dict[str, tuple[str, int]]
    duration_s: float
    storage: str


def read_bag_summary(path: str | Path) -> BagSummary:
    """Topics, message types and counts of a rosbag2 folder (any storage)."""
    from rosbags.highlevel import AnyReader

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"bag: {p} does not exist")
    with AnyReader([p]) as reader:
        topics = {c.topic: (c.msgtype, int(c.msgcount)) for c in reader.connections}
        duration = (reader.end_time - reader.start_time) / 1e9 if reader.connections else 0.0
    storage = "mcap" if any(p.glob("*.mcap")) else "sqlite3"
    return BagSummary(topics, float(duration), storage)
