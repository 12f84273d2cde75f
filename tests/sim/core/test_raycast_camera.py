"""The ray-casting camera (``CameraSpec.backend = "raycast"``): exact on simple scenes,
and the same frames as pybullet's TinyRenderer (the reference backend) along a
warehouse flight and a corridor drive."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dfm2.sim.core.camera import camera_pose, intrinsics
from dfm2.sim.core.cameras import make_camera
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.raycast import BoxRayCaster, Shading
from dfm2.sim.core.schema import ScenarioError
from dfm2.sim.core.specs import CAMERA_BACKENDS, CameraSpec
from dfm2.sim.drone.scenario_io import dump_scenario, loads_scenario
from dfm2.sim.drone.warehouse import generate
from dfm2.sim.drone.world import DroneWorld
from dfm2.sim.ground.corridor_gen import generate_corridor
from dfm2.sim.ground.world import GroundWorld
from dfm2.types import VelocityCommand

SPEC = CameraSpec()  # 240 × 180, 90° horizontal, 20 m
RED = (0.8, 0.2, 0.2)


def _look(x: float, y: float, yaw: float = 0.0, z: float = 1.5) -> np.ndarray:
    return camera_pose(np.array([x, y, z]), yaw, SPEC, forward_offset_m=0.0)


def _caster(boxes: list, **kwargs) -> BoxRayCaster:
    return BoxRayCaster(BoxSet.from_boxes(boxes), np.array([RED] * len(boxes)), **kwargs)


def test_a_wall_ahead_gives_its_distance_id_and_shaded_colour() -> None:
    wall = ((5.5, 0.0, 3.0), (1.0, 40.0, 20.0), 0.0)  # front face 5 m ahead, fills the view
    frame = _caster([wall], floor_rgb=None).render(SPEC, _look(0.0, 0.0, z=3.0))
    assert (frame.labels == 2).all()
    np.testing.assert_allclose(frame.depth_m, 5.0, rtol=1e-6)  # along the optical axis
    factor = Shading().face_factors(np.zeros(1))[0, 0]  # the box's −x face
    np.testing.assert_array_equal(frame.rgb[90, 120], (np.array(RED) * factor * 255).astype(int))


def test_nothing_in_view_is_background_at_infinite_depth() -> None:
    behind = ((-5.0, 0.0, 1.5), (1.0, 1.0, 1.0), 0.0)
    too_far = ((30.0, 0.0, 1.5), (1.0, 1.0, 1.0), 0.0)
    frame = _caster([behind, too_far], floor_rgb=None).render(SPEC, _look(0.0, 0.0))
    assert (frame.labels == 0).all() and np.isinf(frame.depth_m).all()
    assert (frame.rgb == 255).all()


def test_floor_depth_per_row_and_an_object_wins_over_the_floor_under_it() -> None:
    K = intrinsics(SPEC)
    mat = ((4.0, 0.0, 0.0), (1.0, 1.0, 0.0), 0.0)  # zero-thickness box lying on the floor
    frame = _caster([mat]).render(SPEC, _look(0.0, 0.0))
    v = np.arange(int(K[1, 2]) + 10, SPEC.height_px)
    np.testing.assert_allclose(frame.depth_m[v, 0], 1.5 * K[1, 1] / (v - K[1, 2]), rtol=1e-5)
    assert (frame.labels[v, 0] == 1).all()
    # the mat's centre, 4 m ahead on the floor: row where the floor is 4 m away
    row = round(K[1, 2] + 1.5 * K[1, 1] / 4.0)
    assert frame.labels[row, 120] == 2


def test_equal_depth_goes_to_the_box_drawn_first() -> None:
    box = ((5.0, 0.0, 1.5), (1.0, 1.0, 1.0), 0.0)
    first_second = _caster([box, box], draw_order=np.array([1, 0])).render(SPEC, _look(0.0, 0.0))
    assert first_second.labels[90, 120] == 3  # box 1 is drawn first
    assert _caster([box, box]).render(SPEC, _look(0.0, 0.0)).labels[90, 120] == 2


def test_a_yawed_box_seen_corner_on() -> None:
    diamond = ((5.0, 0.0, 1.5), (1.0, 1.0, 1.0), np.pi / 4)  # a corner points at the camera
    frame = _caster([diamond], floor_rgb=None).render(SPEC, _look(0.0, 0.0))
    corner = 5.0 - np.sqrt(0.5)
    assert frame.depth_m[89, 120] == pytest.approx(corner, abs=0.02)
    # both visible faces are lit differently and split the box at the corner's column
    assert (frame.rgb[89, 115] != frame.rgb[89, 125]).any()


def test_bad_inputs_are_named() -> None:
    boxes = BoxSet.from_boxes([((5.0, 0.0, 1.5), (1.0, 1.0, 1.0), 0.0)])
    with pytest.raises(ValueError, match="rgb: expected shape"):
        BoxRayCaster(boxes, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="draw_order"):
        BoxRayCaster(boxes, np.zeros((1, 3)), draw_order=np.array([3]))
    with pytest.raises(ValueError, match="camera.backend: must be one of raycast, tinyrenderer"):
        make_camera("povray", None, None)  # type: ignore[arg-type]


def test_scenario_files_carry_the_backend_and_refuse_an_unknown_one() -> None:
    scenario = generate(1)
    text = dump_scenario(replace(scenario, camera=replace(scenario.camera, backend="tinyrenderer")))
    assert loads_scenario(text).camera.backend == "tinyrenderer"
    assert generate(1).camera.backend == "raycast"
    with pytest.raises(ScenarioError, match=r"camera\.backend: must be one of raycast"):
        loads_scenario(text.replace('backend = "tinyrenderer"', 'backend = "povray"'))


def _with_backend(scenario, backend: str):
    return replace(scenario, camera=replace(scenario.camera, backend=backend))


def _frames(world, scenario, command: VelocityCommand, steps: int) -> tuple[list, list]:
    obs = world.reset(scenario, seed=1)
    frames = [obs.frame]
    for _ in range(steps):
        obs = world.step(command)
        if obs.frame is not None:
            frames.append(obs.frame)
        if obs.done:
            break
    labels = [world.scene_truth.labels_at(f.t_s) for f in frames]
    world.close()
    return frames, labels


def _assert_same_frames(cast: tuple, reference: tuple, min_label_share: float) -> None:
    (frames, labels), (ref_frames, ref_labels) = cast, reference
    assert len(frames) == len(ref_frames) >= 8
    for a, b, a_ids, b_ids in zip(frames, ref_frames, labels, ref_labels, strict=True):
        np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
        np.testing.assert_array_equal(a.K, b.K)
        same = a_ids == b_ids
        assert same.mean() >= min_label_share
        hit = same & np.isfinite(b.depth_m)
        np.testing.assert_array_equal(np.isinf(a.depth_m[same]), np.isinf(b.depth_m[same]))
        assert np.abs(a.depth_m[hit] - b.depth_m[hit]).max() <= 0.01  # [m]
        grey = np.abs(a.rgb.astype(int) - b.rgb.astype(int)).max(axis=-1)[same]
        assert (grey <= 4).mean() >= 0.99


def test_warehouse_flight_frames_match_tinyrenderer() -> None:
    """Seed-1 warehouse from the open area into an aisle: ≥ 99.5 % of label pixels
    agree in every frame, depth within 1 cm where both see the same object."""
    scenario = generate(1)
    start = (scenario.world.aisles[3].start_m[0] - 3.0, scenario.world.aisles[3].start_m[1], 1.5)
    scenario = replace(scenario, robot=replace(scenario.robot, start_m=start))
    turn = VelocityCommand(2.0, -0.1, 0.0, 0.3)
    cast = _frames(DroneWorld(), _with_backend(scenario, "raycast"), turn, 30)
    ref = _frames(DroneWorld(), _with_backend(scenario, "tinyrenderer"), turn, 30)
    _assert_same_frames(cast, ref, 0.995)


def test_corridor_drive_frames_match_tinyrenderer() -> None:
    """Corridor seed 1, 160 × 120, both backends at the true camera poses of one drive
    (the frames a corridor world hands out carry the visual-odometry estimate, which
    depends on the images). Where walls meet, the pixel column on their shared edge
    may go to either wall (0.6 % of a frame), so ≥ 99 % here."""
    scenario = generate_corridor(1)
    world = GroundWorld()
    obs = world.reset(scenario, seed=1)
    while world.t_s < 6.0 and not obs.done:
        obs = world.step(VelocityCommand(0.8, 0.0, 0.0, 0.25))
    poses = [world.scene_truth.camera_pose_at(t) for t in world.scene_truth.times_s]
    cameras = [make_camera(b, world._client, world._built, fast=False) for b in CAMERA_BACKENDS]
    views = [[camera.capture(scenario.camera, T) for T in poses] for camera in cameras]
    world.close()
    cast, ref = ((v, [f.labels for f in v]) for v in views)
    _assert_same_frames(cast, ref, 0.99)
