"""The two camera backends a world renders its frames with (``CameraSpec.backend``).

* ``"raycast"`` (default): :class:`~dfm2.sim.core.raycast.BoxRayCaster`, one ray per
  pixel against the world's boxes (a few ms per 240×180 frame);
* ``"tinyrenderer"``: pybullet's CPU rasteriser (:func:`~dfm2.sim.core.camera.render`),
  the reference the ray-caster is tested against; with ``fast=True`` it draws only
  the boxes that can show in the frame and the floor in closed form (same image).

Both give a :class:`LabelledFrame`: RGB, metric depth, instance ids (0 nothing,
1 floor, box i → i + 2), K and the camera pose, in the conventions of
:mod:`dfm2.sim.core.camera`. Both read the boxes' colours back from the world's
pybullet scene, so colours a world sets after building (the corridor's surfaces)
show in either.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.camera import LabelledFrame, ViewCuller, render, take_over_floor
from dfm2.sim.core.raycast import BoxRayCaster
from dfm2.sim.core.specs import CAMERA_BACKENDS, CameraSpec
from dfm2.sim.core.world_builder import (
    BoxVisibility,
    BuiltWorld,
    box_rgba,
    draw_order,
    instance_image,
)


class WorldCamera(Protocol):
    """What a world renders a frame with."""

    def capture(self, spec: CameraSpec, T_world_cam: NDArray[np.float64]) -> LabelledFrame:
        """The frame of camera ``spec`` at pose T_world_cam (camera-to-world, OpenCV RDF)."""
        ...


class RayCastCamera:
    """The ``"raycast"`` backend over a built world (colours read from ``client``)."""

    def __init__(self, client: object, world: BuiltWorld) -> None:
        self.caster = BoxRayCaster(
            world.obstacles, box_rgba(client, world)[:, :3], draw_order=draw_order(world)
        )

    def capture(self, spec: CameraSpec, T_world_cam: NDArray[np.float64]) -> LabelledFrame:
        return self.caster.render(spec, T_world_cam)


class TinyRendererCamera:
    """The ``"tinyrenderer"`` backend: pybullet's TinyRenderer on ``client``.

    fast: hide the boxes that cannot show in a frame (:class:`ViewCuller`) and draw
    the floor in closed form (:func:`take_over_floor`); the image is the same.
    """

    def __init__(self, client: object, world: BuiltWorld, fast: bool = True) -> None:
        self._client, self._world = client, world
        self._culler = ViewCuller(world.obstacles) if fast else None
        self._visibility = BoxVisibility(client, world) if fast else None
        self._floor = take_over_floor(client, world.floor_body, world.obstacles) if fast else None

    def capture(self, spec: CameraSpec, T_world_cam: NDArray[np.float64]) -> LabelledFrame:
        if self._culler is not None and self._visibility is not None:
            self._visibility.apply(self._culler.visible(spec, T_world_cam))
        img = render(self._client, spec, T_world_cam, floor=self._floor)
        labels = instance_image(img.segmentation, self._world)
        return LabelledFrame(img.rgb, img.depth_m, labels, img.K, img.T_world_cam)


def make_camera(backend: str, client: object, world: BuiltWorld, fast: bool = True) -> WorldCamera:
    """The camera of ``backend`` (one of :data:`CAMERA_BACKENDS`) over a built world in
    pybullet ``client`` (``fast``: the TinyRenderer shortcuts, see
    :class:`TinyRendererCamera`)."""
    if backend == "raycast":
        return RayCastCamera(client, world)
    if backend == "tinyrenderer":
        return TinyRendererCamera(client, world, fast=fast)
    raise ValueError(
        f"camera.backend: must be one of {', '.join(CAMERA_BACKENDS)}, got {backend!r}"
    )
