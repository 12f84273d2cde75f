"""Turn labelled boxes into pybullet bodies, instance labels and obstacle boxes (every
object of both embodiments' worlds is a box; each embodiment lists its own)."""

from __future__ import annotations

import hashlib
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.specs import Vec3

Box = tuple[Vec3, Vec3, float]
"""(center [m], size [m], yaw [rad]) of one box, world ENU."""
LabelledBox = tuple[str, Box]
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


def labelled_box(
    label: str, center: Sequence[float], size: Sequence[float], yaw: float
) -> LabelledBox:
    """``(label, (center, size, yaw))`` with every number a Python float."""
    c, sz = tuple(float(v) for v in center), tuple(float(v) for v in size)
    return label, ((c[0], c[1], c[2]), (sz[0], sz[1], sz[2]), float(yaw))


def build_world(client: object, groups: Sequence[Sequence[LabelledBox]]) -> BuiltWorld:
    """Create the boxes of ``groups`` in pybullet ``client`` (its ``planeId`` plane is
    the floor).

    Instance ids follow the boxes in order (group by group): 0 = nothing, 1 = floor,
    box i is i + 2. Every box becomes one visual link of a fixed multibody (120 links
    each: pybullet's limit is 127), which renders faster than hundreds of separate
    bodies while the segmentation mask still tells objects apart by link index. The
    boxes carry no pybullet collision shapes: crashes are geometric checks against
    ``obstacles``, so pybullet only collides a vehicle with the floor. TinyRenderer
    draws bodies in creation order and shades a pixel only if it passes the depth test
    then, so the *last* group (what stands in front) is made first and the first
    (walls, which hide nothing) last.
    """
    import pybullet as pb

    p = client
    label_names: dict[int, str] = {1: "floor"}
    p.setCollisionFilterGroupMask(p.planeId, -1, _STATIC_GROUP, _DYNAMIC_MASK)
    # A plain concrete-grey floor: texture sampling costs ~10 % of a CPU render.
    p.changeVisualShape(p.planeId, -1, textureUniqueId=-1, rgbaColor=label_color("floor"))
    boxes = [box for group in groups for _, box in group]
    box_labels = [label for group in groups for label, _ in group]
    bounds = [0, *itertools.accumulate(len(group) for group in groups)]
    # pybullet keeps at most 127 links per multibody: chunk the boxes, last group first.
    chunks = [
        range(start, min(start + LINKS_PER_BODY, end))
        for begin, end in reversed(list(itertools.pairwise(bounds)))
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


def box_links(world: BuiltWorld) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(B,) pybullet body id and (B,) link index of every box of a built world."""
    n = len(world.obstacle_labels)
    body = np.full(n, -1, dtype=np.int64)
    link = np.full(n, -1, dtype=np.int64)
    for b, first in enumerate(world.body_first_instance):
        count = int(world.body_link_count[b])
        if first >= 0 and count > 0:
            box = np.arange(count) + int(first) - 2
            body[box], link[box] = b, np.arange(count)
    return body, link


def box_rgba(client: object, world: BuiltWorld) -> NDArray[np.float64]:
    """(B, 4) colour of every box as pybullet holds it now (read back, so colours set
    after :func:`build_world` count; white if pybullet reports none)."""
    colors: dict[tuple[int, int], tuple[float, ...]] = {}
    for b in np.flatnonzero(world.body_first_instance >= 0):
        for shape in client.getVisualShapeData(int(b)):  # type: ignore[attr-defined]
            colors[(int(shape[0]), int(shape[1]))] = tuple(float(v) for v in shape[7])
    body, link = box_links(world)
    rgba = [
        colors.get((int(b), int(k)), (1.0, 1.0, 1.0, 1.0)) for b, k in zip(body, link, strict=True)
    ]
    return np.array(rgba, dtype=float).reshape(-1, 4)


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
        self.body, self.link = box_links(world)
        self._rgba = [tuple(c) for c in box_rgba(client, world).tolist()]
        self.shown = np.ones(len(self.body), dtype=bool)

    def apply(self, visible: NDArray[np.bool_]) -> None:
        """Show the boxes where ``visible`` (B,) is True, hide the others."""
        visible = np.asarray(visible, dtype=bool)
        for i in np.flatnonzero(visible != self.shown):
            rgba = self._rgba[i] if visible[i] else (*self._rgba[i][:3], 0.0)
            self._client.changeVisualShape(  # type: ignore[attr-defined]
                int(self.body[i]), int(self.link[i]), rgbaColor=rgba
            )
        self.shown = visible.copy()


def draw_order(world: BuiltWorld) -> NDArray[np.int64]:
    """(B,) box indices in the order TinyRenderer draws them: body by body in creation
    order (pybullet ids grow), link by link."""
    bodies = np.flatnonzero(world.body_first_instance >= 0)
    runs = [np.arange(world.body_link_count[b]) + world.body_first_instance[b] - 2 for b in bodies]
    return np.concatenate(runs).astype(np.int64) if runs else np.zeros(0, dtype=np.int64)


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
