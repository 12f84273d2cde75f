"""What the rosbag tests write at a mission's start: a calibration and a one-box truth."""

from __future__ import annotations

from dfm2.monitor import Calibration
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.truth import SceneTruth


def calibration(theta: float) -> Calibration:
    """A calibration with threshold ``theta`` [m] (and made-up noise statistics)."""
    return Calibration(theta, 0.01, 0.005, 0.04, 0.012, 0.006, 0.05, 100)


def one_fan_truth() -> SceneTruth:
    """A SceneTruth of one box, instance 2, "floor fan"."""
    truth = SceneTruth()
    truth.reset({2: "floor fan"}, BoxSet.from_boxes([((1.0, 2.0, 0.5), (1.0, 1.0, 1.0), 0.0)]))
    return truth
