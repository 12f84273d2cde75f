"""Turn a :class:`Scenario` into pybullet bodies, instance labels and obstacle boxes."""

from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.drone.scenario import HazardSpec, Scenario

WALL_THICKNESS_M = 0.2
LINKS_PER_BODY = 120  # pybullet keeps at most 127 links in one multibody
_LINK_SLOTS = 129  # values of (segmentation >> 24) = link index + 1 that pybullet can write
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
    groups = [0]  # boxes [groups[k], groups[k + 1]) are walls, racks, then the rest
    if scenario.world.walls:
        t = WALL_THICKNESS_M
        for center, size in (
            ((sx / 2, -t / 2, sz / 2), (sx + 2 * t, t, sz)),
            ((sx / 2, sy + t / 2, sz / 2), (sx + 2 * t, t, sz)),
            ((-t / 2, sy / 2, sz / 2), (t, sy, sz)),
            ((sx + t / 2, sy / 2, sz / 2), (t, sy, sz)),
        ):
            add_box("wall", center, size, 0.0)
    groups.append(len(boxes))
    for rack in scenario.world.racks:
        add_box(rack.label, rack.center_m, rack.size_m, rack.yaw_rad)
    groups.append(len(boxes))
    for item in scenario.clutter:
        add_box(item.label, item.center_m, item.size_m, item.yaw_rad)
    for h in scenario.hazards:
        center, size = hazard_body(h)
        add_box(h.label, center, size, h.yaw_rad if h.kind != "vent" else 0.0)

    groups.append(len(boxes))
    # pybullet keeps at most 127 links per multibody: chunk the boxes. TinyRenderer
    # draws bodies in creation order and shades a pixel only if it passes the depth
    # test then, so what stands in front (clutter, hazard bodies) is made first,
    # racks next and the walls, which hide nothing, last.
    chunks = [
        range(start, min(start + LINKS_PER_BODY, end))
        for begin, end in reversed(list(itertools.pairwise(groups)))
        for start in range(begin, end, LINKS_PER_BODY)
    ]
    body_first: dict[int, int] = {}
    body_count: dict[int, int] = {}
    for chunk in chunks:
        start = chunk.start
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


class BoxVisibility:
    """Show or hide each box of a built world in pybullet's renderer, per frame.

    Hiding sets a box link's alpha to 0, which pybullet's TinyRenderer skips before
    touching a triangle or a pixel (it does not skip a link outside the view: it
    still scans the screen-space bounding box of every triangle in front of the
    camera). Showing restores the colour the link had when this object was made
    (read back from pybullet, so colours set after :func:`build_world` are kept).
    """

    def __init__(self, client: object, world: BuiltWorld) -> None:
        self._client = client
        n = len(world.obstacle_labels)
        self.body = np.full(n, -1, dtype=np.int64)
        self.link = np.full(n, -1, dtype=np.int64)
        colors: dict[tuple[int, int], tuple[float, ...]] = {}
        for body, first in enumerate(world.body_first_instance):
            count = int(world.body_link_count[body])
            if first < 0 or count == 0:
                continue
            box = np.arange(count) + int(first) - 2
            self.body[box], self.link[box] = body, np.arange(count)
            for shape in client.getVisualShapeData(body):  # type: ignore[attr-defined]
                colors[(int(shape[0]), int(shape[1]))] = tuple(float(v) for v in shape[7])
        self._rgba = [
            colors.get((int(b), int(k)), (1.0, 1.0, 1.0, 1.0))
            for b, k in zip(self.body, self.link, strict=True)
        ]
        self.shown = np.ones(n, dtype=bool)

    def apply(self, visible: NDArray[np.bool_]) -> None:
        """Show the boxes where ``visible`` (B,) is True, hide the others."""
        visible = np.asarray(visible, dtype=bool)
        for i in np.flatnonzero(visible != self.shown):
            rgba = self._rgba[i] if visible[i] else (*self._rgba[i][:3], 0.0)
            self._client.changeVisualShape(  # type: ignore[attr-defined]
                int(self.body[i]), int(self.link[i]), rgbaColor=rgba
            )
        self.shown = visible.copy()


def instance_image(seg: NDArray[np.int64], world: BuiltWorld) -> NDArray[np.int32]:
    """Per-pixel instance ids (H, W) from pybullet's object-and-link segmentation.

    One table look-up per pixel: pybullet writes body + (link + 1) << 24, −1 for none.
    """
    seg = np.asarray(seg, dtype=np.int64)
    slots = _LINK_SLOTS
    n_bodies = max(len(world.body_first_instance), world.floor_body + 1)
    table = np.zeros(n_bodies * slots + 1, dtype=np.int32)  # last entry: not a box
    for body in np.flatnonzero(world.body_first_instance >= 0):
        count = min(int(world.body_link_count[body]), slots - 1)
        start = body * slots + 1  # link 0
        table[start : start + count] = world.body_first_instance[body] + np.arange(count)
    if world.floor_body >= 0:
        table[world.floor_body * slots : (world.floor_body + 1) * slots] = 1
    body, slot = seg & ((1 << 24) - 1), seg >> 24
    known = (seg >= 0) & (body < n_bodies) & (slot < slots)
    return table[np.where(known, body * slots + slot, len(table) - 1)]
