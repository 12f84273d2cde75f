"""The fast camera path (view culling, closed-form floor) draws the same frames as a
full pybullet render, and the intrinsics match where TinyRenderer samples pixels."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from drone_scenes import WEAK_VENT, aisle

from dfm2.sim.core.camera import ViewCuller, camera_pose, intrinsics, render
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.drone.scenario import CameraSpec
from dfm2.sim.drone.warehouse import generate
from dfm2.sim.drone.world import DroneWorld, DroneWorldConfig
from dfm2.types import VelocityCommand

SPEC = CameraSpec()  # 240 × 180, 90° horizontal, 20 m


def _look(x: float, y: float, yaw: float = 0.0, z: float = 1.5) -> np.ndarray:
    return camera_pose(np.array([x, y, z]), yaw, SPEC, forward_offset_m=0.0)


def test_culler_keeps_what_shows_and_drops_what_cannot() -> None:
    rack = ((10.0, 0.0, 2.0), (1.0, 6.0, 4.0), 0.0)  # across the view, 9.5 m ahead
    boxes = BoxSet.from_boxes(
        [
            rack,
            ((14.0, 0.0, 1.0), (0.8, 0.8, 0.8), 0.0),  # 1: behind the rack → hidden
            ((14.0, 5.0, 1.0), (0.8, 0.8, 0.8), 0.0),  # 2: beside the rack's end → visible
            ((-3.0, 0.0, 1.0), (0.8, 0.8, 0.8), 0.0),  # 3: behind the camera
            ((30.0, 0.0, 1.0), (0.8, 0.8, 0.8), 0.0),  # 4: beyond max range (and the rack)
            ((5.0, 9.0, 1.0), (0.8, 0.8, 0.8), 0.0),  # 5: outside the 90° view, to the left
            ((14.0, 0.0, 5.0), (0.8, 0.8, 0.8), 0.0),  # 6: above the rack's top → visible
            ((10.0, 0.0, 2.0), (0.5, 0.5, 0.5), 0.0),  # 7: inside the rack → hidden
        ]
    )
    culler = ViewCuller(boxes)
    assert list(culler.occluders) == [0]
    visible = culler.visible(SPEC, _look(0.0, 0.0))
    assert list(visible) == [True, False, True, False, False, False, True, False]
    # From beside the rack's far end the box behind it is in plain view.
    assert culler.visible(SPEC, _look(14.0, 8.0, yaw=-np.pi / 2))[1]


def test_an_occluder_closer_than_the_near_plane_reach_hides_nothing() -> None:
    wall = ((0.1, 0.0, 1.5), (0.1, 4.0, 3.0), 0.0)  # 5 cm from the camera
    boxes = BoxSet.from_boxes([wall, ((3.0, 0.0, 1.5), (1.0, 1.0, 1.0), 0.0)])
    assert ViewCuller(boxes).visible(SPEC, _look(0.0, 0.0))[1]


def _flight_frames(world: DroneWorld, scenario, steps: int) -> tuple[list, list]:
    """The frames of a short flight and, beside each, its instance-id image from the
    simulator's truth (a frame carries no labels)."""
    obs = world.reset(scenario, seed=1)
    frames = [obs.frame]
    for _ in range(steps):
        obs = world.step(VelocityCommand(2.0, -0.1, 0.0, 0.3))
        if obs.frame is not None:
            frames.append(obs.frame)
    labels = [world.scene_truth.labels_at(f.t_s) for f in frames]
    for f, ids in zip(frames, labels, strict=True):
        assert ids.shape == f.depth_m.shape and ids.dtype == np.int32
    return frames, labels


@pytest.mark.slow
def test_fast_render_draws_the_full_render_along_a_warehouse_flight() -> None:
    """Seed-1 warehouse, open area into the aisle: same labels, colours and depth."""
    scenario = generate(1)
    start = np.array(
        [scenario.world.aisles[3].start_m[0] - 3.0, scenario.world.aisles[3].start_m[1]]
    )
    scenario = replace(
        scenario,
        robot=replace(scenario.robot, start_m=(*start, 1.5)),
        camera=replace(scenario.camera, backend="tinyrenderer"),
    )
    fast_world = DroneWorld()
    fast, fast_ids = _flight_frames(fast_world, scenario, 60)
    shown = ViewCuller(fast_world.obstacles).visible(scenario.camera, fast[-1].T_world_cam)
    assert shown.sum() < 0.2 * len(shown)  # the culling is doing something
    full, full_ids = _flight_frames(DroneWorld(DroneWorldConfig(fast_render=False)), scenario, 60)
    assert len(fast) == len(full) == 31
    for a, b, a_ids, b_ids in zip(fast, full, fast_ids, full_ids, strict=True):
        np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
        same = a_ids == b_ids
        assert same.mean() > 0.9995  # ties where a box stands on the floor may flip
        assert set(np.unique(a_ids)) == set(np.unique(b_ids))
        np.testing.assert_array_equal(a.rgb[same], b.rgb[same])
        np.testing.assert_array_equal(np.isinf(a.depth_m), np.isinf(b.depth_m))
        hit = same & np.isfinite(a.depth_m)
        np.testing.assert_allclose(a.depth_m[hit], b.depth_m[hit], rtol=1e-4, atol=2e-3)
        np.testing.assert_array_equal(a.K, b.K)
    again, again_ids = _flight_frames(DroneWorld(), scenario, 20)  # same seed → same images
    for a, b, a_ids, b_ids in zip(again, fast, again_ids, fast_ids, strict=False):
        assert a.t_s == b.t_s
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a_ids, b_ids)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)


def test_a_vent_grille_lying_on_the_floor_shows_as_the_vent() -> None:
    world = DroneWorld()
    frame = world.reset(aisle([WEAK_VENT], start=(9.0, 5.0, 1.5)), seed=1).frame  # 3 m short
    assert frame is not None
    ids = world.scene_truth.labels_at(frame.t_s)
    world.close()
    labels = {world.label_names[int(i)] for i in np.unique(ids) if i > 0}
    assert {"floor", "floor air vent", "storage rack"} <= labels


def test_intrinsics_match_where_tinyrenderer_samples_pixels() -> None:
    """Principal point (W/2, H/2 − 1): a vertical edge a quarter pixel right of cx
    is first covered in column cx + 1; the floor's depth per row is h·f / (v − cy)."""
    import pybullet as pb
    import pybullet_data
    from pybullet_utils import bullet_client

    client = bullet_client.BulletClient(connection_mode=pb.DIRECT)
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    client.loadURDF("plane.urdf", useFixedBase=True)
    K = intrinsics(SPEC)
    f, cx, cy = K[0, 0], K[0, 2], K[1, 2]
    assert (cx, cy) == (SPEC.width_px / 2, SPEC.height_px / 2 - 1)
    distance = 5.0
    # a wall 5 m ahead on the camera's right whose left edge is at u = cx + 0.25
    edge_y = -0.25 / f * distance  # camera right is world −y
    wall = client.createVisualShape(pb.GEOM_BOX, halfExtents=[0.5, 5.0, 5.0])
    client.createMultiBody(
        baseVisualShapeIndex=wall, basePosition=[distance + 0.5, edge_y - 5.0, 1.0]
    )
    img = render(client, SPEC, _look(0.0, 0.0))
    client.disconnect()
    row = img.segmentation[int(cy) - 20]  # above the floor
    assert row[int(cx)] == -1 and row[int(cx) + 1] >= 0
    v = np.arange(int(cy) + 10, SPEC.height_px)  # rows whose floor is within 20 m
    floor_depth = img.depth_m[v, 0]
    np.testing.assert_allclose(floor_depth, 1.5 * f / (v - cy), rtol=2e-3)
