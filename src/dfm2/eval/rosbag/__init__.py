"""Missions as ROS 2 bags (rosbag2, MCAP storage) in standard messages and REP-103/105
frames, written with the ``rosbags`` library (no ROS installation needed).

* :class:`RosConventions` — topic names and frame ids (defaults: a drone with a
  RealSense-style camera; docs/rosbag.md lists every topic);
* :class:`MissionRecorder` — writes one mission's odometry, setpoints, camera images,
  camera info and transforms (plus the simulator's truth on ``/dfm2/truth/*``, for
  scoring only) as the mission is flown;
* :func:`read_mission_log` — a bag (rosbag2 or ROS 1, any topic names through a
  TOML topic map, :func:`load_topic_map`) read back into states, setpoints and camera
  frames (:class:`MissionLog`), every problem a :class:`BagError` naming the topic;
* :func:`read_bag_summary` — topics, types and message counts of a bag.

Needs the ``ros`` extra (``pip install dfm2[ros]``).
"""

from dfm2.eval.rosbag.conventions import RosConventions
from dfm2.eval.rosbag.read import BagError, MissionLog, load_topic_map, read_mission_log
from dfm2.eval.rosbag.record import MissionRecorder, read_bag_summary

__all__ = [
    "BagError",
    "MissionLog",
    "MissionRecorder",
    "RosConventions",
    "load_topic_map",
    "read_bag_summary",
    "read_mission_log",
]
