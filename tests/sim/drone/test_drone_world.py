"""DroneWorld: wind pushes the drone, crashes are detected, the camera is metric and
labelled, and runs are deterministic."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from drone_scenes import AISLE_Y_M, DEFAULT_FAN, WEAK_VENT, aisle, box_ahead

from dfm2.sim.drone.world import DroneWorld
from dfm2.types import VelocityCommand

CRUISE = VelocityCommand(1.5, 0.0, 0.0, 0.0)


def _fly(world: DroneWorld, scenario, command=CRUISE, seed: int = 1, max_steps: int = 2000):
    obs = world.reset(scenario, seed=seed)
    positions = [obs.state.position_m]
    while not obs.done and len(positions) < max_steps:
        obs = world.step(command)
        positions.append(obs.state.position_m)
    return obs, np.array(positions)


@pytest.fixture(scope="module")
def world() -> DroneWorld:
    w = DroneWorld()
    yield w
    w.close()


@pytest.mark.slow
def test_fan_pushes_a_cruising_drone_and_a_weak_vent_barely(world: DroneWorld) -> None:
    obs, calm = _fly(world, aisle())
    assert obs.outcome == "goal"
    assert np.abs(calm[:, 1] - AISLE_Y_M).max() < 0.05
    assert np.abs(calm[5:, 2] - 1.5).max() < 0.06  # altitude hold: no sag
    obs, fan = _fly(world, aisle([DEFAULT_FAN]))
    fan_push = np.abs(fan[:, 1] - AISLE_Y_M).max()
    assert fan_push >= 0.5, fan_push  # the physics calibration of docs/simulator.md
    _, vent = _fly(world, aisle([WEAK_VENT]))
    vent_push = np.linalg.norm(vent[:, 1:] - [AISLE_Y_M, 1.5], axis=1).max()
    assert vent_push < 0.25 * fan_push


def test_hovering_drone_drifts_in_a_jet_and_not_without_it(world: DroneWorld) -> None:
    in_jet = (12.0, 4.5, 1.5)  # 1 m in front of the fan outlet
    hover = VelocityCommand()
    _, still = _fly(world, aisle(start=in_jet), command=hover, max_steps=60)
    _, pushed = _fly(world, aisle([DEFAULT_FAN], start=in_jet), command=hover, max_steps=60)
    assert np.linalg.norm(still[-1] - still[0]) < 0.05
    assert pushed[-1, 1] - pushed[0, 1] > 0.15  # downwind is +y


def test_flying_into_a_rack_is_a_crash_naming_the_rack(world: DroneWorld) -> None:
    obs, path = _fly(world, aisle(), command=VelocityCommand(0.0, 1.0, 0.0, 0.0))
    assert obs.done and obs.crashed and obs.outcome == "crash"
    assert world.result is not None and world.result.crash_label == "storage rack"
    # the envelope (0.25 m) touches the rack face at y = 6.5
    assert path[-1, 1] == pytest.approx(6.5 - 0.25, abs=0.1)
    with pytest.raises(ValueError, match="^world: the episode has ended"):
        world.step(CRUISE)


@pytest.mark.parametrize("distance_m", [2.0, 5.0])
def test_depth_of_a_known_box_is_metric_and_labelled(world: DroneWorld, distance_m: float) -> None:
    obs = world.reset(box_ahead(distance_m), seed=1)
    frame = obs.frame
    assert frame is not None
    h, w = frame.depth_m.shape
    assert frame.rgb.shape == (h, w, 3) and frame.rgb.dtype == np.uint8
    cy, cx = h // 2, w // 2
    centre = frame.depth_m[cy - 1 : cy + 2, cx - 1 : cx + 2]
    # the drone hovers a few mm off its spawn point: compare with its true position
    true_depth = (
        box_ahead(distance_m).clutter[0].center_m[0] - 0.5 - (obs.state.position_m[0] + 0.1)
    )
    np.testing.assert_allclose(centre, true_depth, rtol=0.01)
    ids = world.scene_truth.labels_at(frame.t_s)
    assert ids.shape == (h, w)
    assert world.label_names[int(ids[cy, cx])] == "test box"
    assert np.isinf(frame.depth_m[0, 0]) and ids[0, 0] == 0  # sky: no return
    # the drone's camera pose is the true one: the truth keeps the same pose
    np.testing.assert_array_equal(world.scene_truth.camera_pose_at(frame.t_s), frame.T_world_cam)
    # back-projecting the centre pixel through K and T_world_cam lands on the face
    ray = np.linalg.inv(frame.K) @ np.array([cx, cy, 1.0]) * frame.depth_m[cy, cx]
    point = frame.T_world_cam[:3, :3] @ ray + frame.T_world_cam[:3, 3]
    assert point[0] == pytest.approx(box_ahead(distance_m).clutter[0].center_m[0] - 0.5, abs=0.02)


def test_camera_frames_arrive_at_the_camera_rate(world: DroneWorld) -> None:
    obs = world.reset(aisle(), seed=1)
    times = [obs.t_s] if obs.frame is not None else []
    for _ in range(40):  # 2 s at 20 Hz
        obs = world.step(CRUISE)
        if obs.frame is not None:
            times.append(obs.frame.t_s)
    assert len(times) == 21
    np.testing.assert_allclose(np.diff(times), 0.1, atol=1e-9)


TRAJECTORY_SCRIPT = """
import sys, numpy as np
sys.path.insert(0, {tests!r})
from drone_scenes import DEFAULT_FAN, aisle
from dfm2.sim.drone.world import DroneWorld
from dfm2.types import VelocityCommand
w = DroneWorld(); obs = w.reset(aisle([DEFAULT_FAN]), seed=7); P = []
for _ in range(60):
    obs = w.step(VelocityCommand(1.5, 0.2, 0.0, 0.1)); P.append(obs.state.position_m)
np.save(sys.argv[1], np.array(P))
"""


def _trajectory(world: DroneWorld, seed: int) -> np.ndarray:
    obs = world.reset(aisle([DEFAULT_FAN]), seed=seed)
    out = []
    for _ in range(60):
        obs = world.step(VelocityCommand(1.5, 0.2, 0.0, 0.1))
        out.append(obs.state.position_m)
    return np.array(out)


def test_same_seed_same_trajectory_in_process_and_across_processes(
    world: DroneWorld, tmp_path: Path
) -> None:
    a, b = _trajectory(world, 7), _trajectory(world, 7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, _trajectory(world, 8))  # motor noise follows the seed
    script = tmp_path / "traj.py"
    script.write_text(TRAJECTORY_SCRIPT.format(tests=str(Path(__file__).parent)))
    out = tmp_path / "traj.npy"
    subprocess.run([sys.executable, str(script), str(out)], check=True, capture_output=True)
    np.testing.assert_array_equal(np.load(out), a)


def test_binding_pybullet_calls_changes_nothing_in_the_physics(
    world: DroneWorld, monkeypatch: pytest.MonkeyPatch
) -> None:
    import functools

    import pybullet

    import dfm2.sim.drone.world as world_module
    from dfm2.sim.core.pybullet_client import bind_client_calls

    bound = _trajectory(world, 7)
    step = world._env.__dict__["stepSimulation"]  # an instance attribute, not __getattr__
    assert isinstance(step, functools.partial) and step.func is pybullet.stepSimulation
    assert step.keywords == {"physicsClientId": world._env._client}
    assert world._env.LINK_FRAME == pybullet.LINK_FRAME
    monkeypatch.setattr(world_module, "bind_client_calls", lambda client, names: None)
    np.testing.assert_array_equal(_trajectory(world, 7), bound)
    assert "stepSimulation" not in world._env.__dict__
    with pytest.raises(ValueError, match="^names:"):
        bind_client_calls(world._env, ("disconnect",))


def test_bad_use_is_refused_with_clear_errors(world: DroneWorld) -> None:
    fresh = DroneWorld()
    with pytest.raises(ValueError, match="^world: call reset"):
        fresh.step(CRUISE)
    with pytest.raises(ValueError, match="^seed:"):
        fresh.reset(aisle(), seed=0)
    world.reset(aisle(), seed=1)
    with pytest.raises(ValueError, match="^command:"):
        world.step(VelocityCommand(float("nan"), 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="^command:"):
        world.step((1.0, 0.0, 0.0, 0.0))  # type: ignore[arg-type]


def test_commands_are_clipped_to_the_speed_limit(world: DroneWorld) -> None:
    world.reset(aisle(), seed=1)
    for _ in range(120):
        world.step(VelocityCommand(10.0, 0.0, 0.0, 0.0))
    log = world.log.arrays()
    assert log["command"][-1, 0] == pytest.approx(1.5)
    speed = np.linalg.norm(log["velocity_mps"][-40:, :2], axis=1)  # last 2 s
    assert speed.mean() == pytest.approx(1.5, abs=0.2)


def test_a_stuck_robot_times_out_at_the_stall_limit(world: DroneWorld) -> None:
    from dataclasses import replace

    hover = VelocityCommand()
    obs, _ = _fly(world, replace(aisle(), stall_limit_s=2.0, time_limit_s=60.0), hover)
    assert obs.outcome == "timeout" and obs.t_s == pytest.approx(2.0, abs=0.06)
    # flying toward the goal keeps resetting the clock
    obs, _ = _fly(world, replace(aisle(), stall_limit_s=2.0), CRUISE, max_steps=80)
    assert obs.outcome == "running" and obs.t_s > 3.0
