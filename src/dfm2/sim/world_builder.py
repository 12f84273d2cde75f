"""Turn a :class:`Scenario` into pybullet bodies, instance labels and obstacle boxes."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.geometry import BoxSet
from dfm2.sim.scenario import HazardSpec, Scenario

WALL_THICKNESS_M = 0.2
_FIXED_COLORS = {
    "floor": (0.55, 0.55, 0.52, 1.0),
    "wall": (0.85, 0.85, 0.80, 1.0),
    "storage rack": (0.85, 0.45, 0.10, 1.0),
}


@dataclass(frozen=True)
class BuiltWorld:
    """What :func:`build_world` made.

    label_names: instance id → label (0 = nothing); body_to_instance: lookup table
    pybullet body id → instance id; obstacles: every solid box the drone can hit;
    obstacle_labels: label of each obstacle box.
    """

    label_names: dict[int, str]
    body_to_instance: NDArray[np.int32]
    obstacles: BoxSet
    obstacle_labels: tuple[str, ...]


def label_color(label: str) -> tuple[float, float, float, float]:
    """A stable colour per label (so a label looks the same in every world)."""
    if label in _FIXED_COLORS:
        return _FIXED_COLORS[label]
    digest = hashlib.sha1(label.encode()).digest()
    r, g, b = (0.25 + 0.7 * digest[i] / 255.0 for i in range(3))
    return (r, g, b, 1.0)


def hazard_body(h: HazardSpec) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(centre, size) of the object carrying a hazard's outlet.

    A fan's housing sits just behind its outlet plane; a vent grille is a flat box
    under its outlet; a window is a thin frame in the wall behind the opening.
    """
    px, py, pz = h.position_m
    if h.kind == "vent":
        size = h.body_size_m or (h.size_m, h.size_m, 0.2)
        return (px, py, pz - size[2] / 2.0), size
    depth = 0.35 if h.kind == "fan" else 0.1
    size = h.body_size_m or (depth, h.size_m, h.size_m)
    back = depth / 2.0 + 0.02
    return (px - back * np.cos(h.yaw_rad), py - back * np.sin(h.yaw_rad), pz), size


def build_world(client: object, scenario: Scenario) -> BuiltWorld:
    """Create the scenario's bodies in pybullet ``client`` (PyFlyt's plane is the floor)."""
    import pybullet as pb

    p = client
    labels: dict[str, int] = {}
    body_instance: dict[int, int] = {}

    def instance(label: str) -> int:
        return labels.setdefault(label, len(labels) + 1)

    boxes: list[tuple[tuple[float, float, float], tuple[float, float, float], float]] = []
    box_labels: list[str] = []

    def add_box(label: str, center, size, yaw: float, obstacle: bool = True) -> int:
        half = [max(s, 1e-3) / 2.0 for s in size]
        col = p.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
        vis = p.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=label_color(label))
        orn = pb.getQuaternionFromEuler([0.0, 0.0, float(yaw)])
        body = p.createMultiBody(0.0, col, vis, basePosition=list(center), baseOrientation=orn)
        body_instance[body] = instance(label)
        if obstacle:
            boxes.append((tuple(center), tuple(size), float(yaw)))
            box_labels.append(label)
        return body

    body_instance[p.planeId] = instance("floor")
    sx, sy, sz = scenario.world.size_m
    if scenario.world.walls:
        t = WALL_THICKNESS_M
        for center, size in (
            ((sx / 2, -t / 2, sz / 2), (sx + 2 * t, t, sz)),
            ((sx / 2, sy + t / 2, sz / 2), (sx + 2 * t, t, sz)),
            ((-t / 2, sy / 2, sz / 2), (t, sy, sz)),
            ((sx + t / 2, sy / 2, sz / 2), (t, sy, sz)),
        ):
            add_box("wall", center, size, 0.0)
    for rack in scenario.world.racks:
        add_box(rack.label, rack.center_m, rack.size_m, rack.yaw_rad)
    for item in scenario.clutter:
        add_box(item.label, item.center_m, item.size_m, item.yaw_rad)
    for h in scenario.hazards:
        center, size = hazard_body(h)
        add_box(h.label, center, size, h.yaw_rad if h.kind != "vent" else 0.0)

    n_bodies = max(p.getBodyUniqueId(i) for i in range(p.getNumBodies())) + 1
    lut = np.zeros(n_bodies, dtype=np.int32)
    for body, inst in body_instance.items():
        lut[body] = inst
    return BuiltWorld(
        label_names={i: name for name, i in labels.items()},
        body_to_instance=lut,
        obstacles=BoxSet.from_boxes(boxes),
        obstacle_labels=tuple(box_labels),
    )
