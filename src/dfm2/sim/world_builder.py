"""Turn a :class:`Scenario` into pybullet bodies, instance labels and obstacle boxes."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.geometry import BoxSet
from dfm2.sim.scenario import HazardSpec, Scenario

WALL_THICKNESS_M = 0.2
LINKS_PER_BODY = 120  # pybullet keeps at most 127 links in one multibody
_STATIC_GROUP, _DYNAMIC_MASK = 2, 1  # pybullet collision filter: statics meet group 1 only
_FIXED_COLORS = {
    "floor": (0.55, 0.55, 0.52, 1.0),
    "wall": (0.85, 0.85, 0.80, 1.0),
    "storage rack": (0.85, 0.45, 0.10, 1.0),
}


@dataclass(frozen=True)
class BuiltWorld:
    """What :func:`build_world` made.

    label_names: instance id → label (0 = nothing, 1 = floor; box i has id i + 2);
    floor_body: pybullet id of the floor; body_first_instance / body_link_count:
    indexed by pybullet body id, the instance id of link 0 of each static
    multibody (−1 if the body holds no boxes) and its number of links;
    obstacles: every solid box the drone can hit; obstacle_labels: label of each obstacle box.
    """

    label_names: dict[int, str]
    floor_body: int
    body_first_instance: NDArray[np.int64]
    body_link_count: NDArray[np.int64]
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
    """Create the scenario's bodies in pybullet ``client`` (PyFlyt's plane is the floor).

    Every static box (walls, racks, clutter, hazard housings) becomes one visual link
    of a fixed multibody (120 links each: pybullet's limit is 127), which renders
    faster than hundreds of separate bodies while the segmentation mask still tells
    objects apart by link index. The boxes carry no pybullet collision shapes: a
    crash is declared when the collision envelope (a sphere larger than the airframe)
    touches a box, before the physical body could, so pybullet only collides the
    drone with the floor. Each object gets its
    own instance id; ``label_names`` maps instance ids to labels (0 = nothing,
    1 = floor).
    """
    import pybullet as pb

    p = client
    label_names: dict[int, str] = {1: "floor"}
    p.setCollisionFilterGroupMask(p.planeId, -1, _STATIC_GROUP, _DYNAMIC_MASK)
    # A plain concrete-grey floor: texture sampling costs ~10 % of a CPU render.
    p.changeVisualShape(p.planeId, -1, textureUniqueId=-1, rgbaColor=label_color("floor"))
    boxes: list[tuple[tuple[float, float, float], tuple[float, float, float], float]] = []
    box_labels: list[str] = []

    def add_box(label: str, center, size, yaw: float) -> None:
        boxes.append((tuple(float(v) for v in center), tuple(float(v) for v in size), float(yaw)))
        box_labels.append(label)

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

    # pybullet keeps at most 127 links per multibody: chunk the boxes.
    body_first: dict[int, int] = {}
    body_count: dict[int, int] = {}
    for start in range(0, len(boxes), LINKS_PER_BODY):
        chunk = range(start, min(start + LINKS_PER_BODY, len(boxes)))
        viss = []
        for i in chunk:
            half = [max(v, 1e-3) / 2.0 for v in boxes[i][1]]
            viss.append(
                p.createVisualShape(
                    pb.GEOM_BOX, halfExtents=half, rgbaColor=label_color(box_labels[i])
                )
            )
        n = len(chunk)
        body = p.createMultiBody(
            baseMass=0.0,
            basePosition=[0.0, 0.0, 0.0],
            linkMasses=[0.0] * n,
            linkCollisionShapeIndices=[-1] * n,
            linkVisualShapeIndices=viss,
            linkPositions=[list(boxes[i][0]) for i in chunk],
            linkOrientations=[pb.getQuaternionFromEuler([0.0, 0.0, boxes[i][2]]) for i in chunk],
            linkInertialFramePositions=[[0.0, 0.0, 0.0]] * n,
            linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * n,
            linkParentIndices=[0] * n,
            linkJointTypes=[pb.JOINT_FIXED] * n,
            linkJointAxis=[[0.0, 0.0, 1.0]] * n,
        )
        body_first[int(body)] = start + 2  # instance ids: 0 nothing, 1 floor, then boxes
        body_count[int(body)] = n
    for i, label in enumerate(box_labels):
        label_names[i + 2] = label
    size = max([int(p.planeId), *body_first]) + 1
    first = np.full(size, -1, dtype=np.int64)
    count = np.zeros(size, dtype=np.int64)
    for body, f in body_first.items():
        first[body], count[body] = f, body_count[body]
    return BuiltWorld(
        label_names=label_names,
        floor_body=int(p.planeId),
        body_first_instance=first,
        body_link_count=count,
        obstacles=BoxSet.from_boxes(boxes),
        obstacle_labels=tuple(box_labels),
    )


def instance_image(seg: NDArray[np.int64], world: BuiltWorld) -> NDArray[np.int32]:
    """Per-pixel instance ids (H, W) from pybullet's object-and-link segmentation."""
    body = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
    link = np.where(seg >= 0, (seg >> 24) - 1, -1)
    known = (body >= 0) & (body < len(world.body_first_instance))
    b = np.where(known, body, 0)
    first = np.where(known, world.body_first_instance[b], -1)
    count = np.where(known, world.body_link_count[b], 0)
    on_box = (first >= 0) & (link >= 0) & (link < count)
    out = np.where(on_box, first + link, 0).astype(np.int32)
    out[body == world.floor_body] = 1
    return out
