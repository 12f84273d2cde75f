"""End to end in the embedded simulator: the agent calibrates, flies, learns a fan from
one event, re-identifies fans on sight (later in the flight and in the next mission
with the carried library) and survives a broken reasoner; what the baselines' ideas
do (the pro-active lister's fan is passed wider than the geometry-only planner passes
it; an avoid method keeps its radius from a fan it has learned).

The aisle: 3 m wide between two 4 m racks, flown along +x at 1.5 m. Fans stand on
the aisle's edge (housing against the rack face, outlet at y = 3.9) and blow across
it (+y) at the flight height; a little clutter sits along the racks.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from dfm2.agent import ExperienceAgent, MissionSpec, make_agent
from dfm2.reasoning.base import Attribution, CauseReasoner, Experience
from dfm2.sim.drone.scenario import (
    ClutterSpec,
    HazardSpec,
    RackSpec,
    RobotSpec,
    Scenario,
    WorldSpec,
)
from dfm2.sim.drone.world import DroneWorld
from dfm2.sim.perception import bind_simulated_perception
from dfm2.sim.perception.catalogue import appearance_class

pytestmark = pytest.mark.slow

AISLE_Y = 5.0
FAN_Y = 3.9  # outlet of a fan whose housing stands against the rack face (y = 3.5)
FAN = "industrial floor fan"
# Realistic perception (the default) names a fan by a look-alike in some views
# (dfm2.sim.perception: confusion grows with distance and obliquity); which name an
# event settles on is a per-view draw, so these tests take any of them and pin the
# cause by where it lies.
FAN_NAMES = {FAN, *appearance_class(FAN).look_alikes}
RACKS = (RackSpec((15.0, 3.0, 2.0), (30.0, 1.0, 4.0)), RackSpec((15.0, 7.0, 2.0), (30.0, 1.0, 4.0)))
CLUTTER = (
    ClutterSpec("cardboard box", (6.0, 3.2, 0.3), (0.5, 0.5, 0.5)),
    ClutterSpec("wooden crate", (15.0, 6.8, 0.4), (0.6, 0.6, 0.6)),
    ClutterSpec("fire extinguisher", (12.0, 3.3, 0.3), (0.2, 0.2, 0.6)),
)

CALIBRATION_S = 6.0
LATENCY_S = 1.0  # simulated VLM latency: results act 1 s (sim time) after the event closes


def fan(x: float, size_m: float, strength_mps: float = 6.5) -> HazardSpec:
    # 6.5 m/s: a memoryless first pass survives (0.69 m push). With the planner's
    # measured velocity-loop model the drone cruises at the loop's overshoot
    # (≈ 1.65 m/s for a 1.5 m/s setpoint) and 7 m/s pushed it into the rack.
    return HazardSpec(
        "fan", FAN, (x, FAN_Y, 1.5), yaw_rad=np.pi / 2, strength_mps=strength_mps, size_m=size_m
    )


def aisle(hazards=(), goal_x: float = 29.0) -> Scenario:
    return Scenario(
        name="agent-aisle",
        world=WorldSpec(size_m=(30.0, 10.0, 6.0), racks=RACKS),
        robot=RobotSpec(start_m=(1.0, AISLE_Y, 1.5), goal_m=(goal_x, AISLE_Y, 1.5)),
        hazards=tuple(hazards),
        clutter=CLUTTER,
        time_limit_s=40.0,
    )


TWO_FANS = aisle([fan(9.0, 1.0), fan(21.0, 1.3)])  # the second one is larger


def fly(world: DroneWorld, agent: ExperienceAgent, scenario: Scenario, seed: int = 1):
    """Calibrate in the hazard-free copy, then fly the mission; (x (N, 3), ν (N,), obs)."""
    nominal = replace(
        scenario, hazards=tuple(replace(h, strength_mps=0.0) for h in scenario.hazards)
    )
    obs = world.reset(nominal, seed=seed)
    r = scenario.robot
    bind_simulated_perception(agent, world)
    agent.reset(
        MissionSpec(
            np.array([r.start_m, r.goal_m]),
            np.array(r.goal_m),
            calibration_s=CALIBRATION_S,
        )
    )
    while not agent.calibrated and not obs.done:
        obs = world.step(agent.act(obs))
    obs = world.reset(scenario, seed=seed)
    agent.start_mission(obs)
    xs, nus = [], []
    while not obs.done:
        obs = world.step(agent.act(obs))
        xs.append(obs.state.position_m)
        nus.append(agent.tracking_error_m or 0.0)
    return np.array(xs), np.array(nus), obs


def peak_near(xs: np.ndarray, nus: np.ndarray, x0: float, half_m: float = 3.0) -> float:
    near = np.abs(xs[:, 0] - x0) < half_m
    return float(nus[near].max())


@pytest.fixture(scope="module")
def world() -> DroneWorld:
    w = DroneWorld()
    yield w
    w.close()


@pytest.fixture(scope="module")
def dfm2_run(world):
    agent = make_agent("dfm2", library_mode="carry", reasoner_latency_s=LATENCY_S)
    xs, nus, obs = fly(world, agent, TWO_FANS)
    return agent, xs, nus, obs, agent.summary()


def test_droan_gl_flies_the_cluttered_aisle(world) -> None:
    agent = make_agent("droan-gl")
    xs, _nus, obs = fly(world, agent, aisle())
    s = agent.summary()
    assert obs.outcome == "goal", obs.outcome
    assert np.abs(xs[:, 1] - AISLE_Y).max() < 0.3 and s["events"] == [] and s["library"] == []
    assert 0 < s["theta_m"] < 0.3 and s["calibration_error"] is None
    assert s["timings"]["agent_step_ms"] < 25.0  # 50 ms ticks: far below real time
    json.dumps(s)


def test_dfm2_learns_the_fan_from_its_first_event(dfm2_run) -> None:
    agent, _xs, _nus, _obs, s = dfm2_run
    json.dumps(s)
    first = s["events"][0]
    assert first["peak_nu"] > 3 * s["theta_m"]
    assert abs(first["onset_s"] - 5.5) < 1.5  # entering the first fan's jet
    assert first["attribution"]["causes"][0]["description"] in FAN_NAMES
    assert first["ok"] and first["applied_at_s"] >= first["closed_at_s"] + LATENCY_S - 1e-6
    (entry,) = s["library"]
    field = entry["field"]
    assert entry["description"] in FAN_NAMES and entry["n_voxels"] > 10
    assert np.isfinite(field["length_scale_xy_m"]) and np.isfinite(field["length_scale_z_m"])
    assert field["A"] > 0 and field["std_A"] > 0 and field["n_samples"] > 50
    lib_entry = next(iter(agent.library))
    assert np.all(np.abs(lib_entry.cause_centers_m[:, 1] - 3.7) < 0.5)  # on the fan's face
    assert np.all(np.abs(lib_entry.cause_centers_m[:, 0] - 9.0) < 1.5)


def test_dfm2_reidentifies_the_larger_second_fan_and_is_not_fooled_twice(dfm2_run) -> None:
    _agent, xs, nus, obs, s = dfm2_run
    entry_id = s["library"][0]["entry_id"]
    second = [
        i
        for i in s["reidentified"]["instances"]
        if i["entry_id"] == entry_id and abs(i["centroid_m"][0] - 21.0) < 1.5
    ]
    assert second, s["reidentified"]
    assert min(i["first_seen_s"] for i in second) < 11.0  # seen well before reaching it
    assert s["online"]["samples"] > 0
    assert obs.outcome == "goal", obs.outcome
    first_peak, second_peak = peak_near(xs, nus, 10.0), peak_near(xs, nus, 22.0)
    assert second_peak < 0.6 * first_peak, (first_peak, second_peak)
    assert s["timings"]["fast_loop_step_ms"] < 40.0


def test_the_carried_library_recognises_a_new_fan_in_the_next_mission(world, dfm2_run) -> None:
    agent = dfm2_run[0]
    n_before = agent.library.get(dfm2_run[4]["library"][0]["entry_id"]).field.n_samples
    _xs, _nus, obs = fly(world, agent, aisle([fan(14.0, 0.8, 6.0)], goal_x=22.0), seed=2)
    s = agent.summary()
    assert len(s["library"]) >= 1 and s["library"][0]["description"] in FAN_NAMES
    reid = [i for i in s["reidentified"]["instances"] if abs(i["centroid_m"][0] - 14.0) < 1.5]
    assert reid and min(i["first_seen_s"] for i in reid) < 6.0  # before the robot gets there
    assert agent.library.get(s["library"][0]["entry_id"]).field.n_samples > n_before
    assert obs.outcome == "goal", obs.outcome


STRONG_FAN_AISLE = aisle([fan(14.0, 1.3, 7.5)], goal_x=24.0)  # one strong, large fan


def test_one_strong_fan_crashes_droan_gl_but_not_dfm2_that_met_a_fan_before(
    world, dfm2_run
) -> None:
    """Fixed seed: the geometry-only planner is blown into the rack; dfm2, carrying
    the library from the two-fan mission, recognises the fan and climbs over its jet."""
    geometry_xs, geometry_nus, obs = fly(world, make_agent("droan-gl"), STRONG_FAN_AISLE, seed=2)
    assert obs.outcome == "crash", obs.outcome
    agent = dfm2_run[0]
    xs, nus, obs = fly(world, agent, STRONG_FAN_AISLE, seed=2)
    assert obs.outcome == "goal", obs.outcome
    geometry_peak, peak = peak_near(geometry_xs, geometry_nus, 14.0), peak_near(xs, nus, 14.0)
    # the same bound as the re-identified second fan's (measured: 0.42 against 0.79 m)
    assert peak < 0.6 * geometry_peak, (peak, geometry_peak)
    assert xs[np.abs(xs[:, 0] - 14.0) < 0.5, 2].min() > 2.5  # over the jet, not beside it


class RaisingReasoner(CauseReasoner):
    name = "raising"

    def infer(self, experience: Experience) -> Attribution:
        raise RuntimeError("VLM endpoint exploded")


def test_a_failing_reasoner_is_recorded_and_the_agent_keeps_flying(world) -> None:
    agent = make_agent(
        "dfm2", reasoner_latency_s=LATENCY_S, components={"reasoner": RaisingReasoner()}
    )
    xs, _nus, obs = fly(world, agent, aisle([fan(9.0, 1.0)], goal_x=16.0))
    s = agent.summary()
    assert obs.outcome == "goal" and xs[-1, 0] > 15.0
    assert s["events"] and s["library"] == []
    fail = s["events"][0]["failure"]
    assert fail["stage"] == "reason" and "VLM endpoint exploded" in fail["error"]
    assert any(f["stage"] == "reason" for f in s["failures"])
    json.dumps(s)


def face_distance_m(xs: np.ndarray, x0_m: float, size_m: float) -> np.ndarray:
    """(N,) distance [m] of each position (N, 3) to the outlet face of the fan at x0
    (a size × size square in the plane y = FAN_Y, centred at z = 1.5 m)."""
    dx = np.maximum(np.abs(xs[:, 0] - x0_m) - size_m / 2, 0.0)
    dz = np.maximum(np.abs(xs[:, 2] - 1.5) - size_m / 2, 0.0)
    return np.sqrt(dx**2 + (xs[:, 1] - FAN_Y) ** 2 + dz**2)


def test_pro_active_lists_a_fan_in_view_and_passes_it_wider_than_droan_gl(world) -> None:
    """A switched-off fan: nothing pushes, so the clearance is the planner's choice."""
    still = aisle([fan(12.0, 1.0, strength_mps=0.0)], goal_x=22.0)
    geometry_xs, _nus, geometry_obs = fly(world, make_agent("droan-gl"), still)
    agent = make_agent("pro-active")
    xs, _nus, obs = fly(world, agent, still)
    assert geometry_obs.outcome == "goal" and obs.outcome == "goal", obs.outcome
    listed = agent.summary()["anticipative"]["listed"]
    assert any(e["description"] in FAN_NAMES for e in listed), listed
    geometry_gap = face_distance_m(geometry_xs, 12.0, 1.0).min()
    gap = face_distance_m(xs, 12.0, 1.0).min()
    assert gap > geometry_gap + 0.3, (gap, geometry_gap)


@pytest.mark.parametrize("method, radius_m", [("dfm2-avoid-1.5", 1.5)])
def test_an_avoid_method_keeps_its_radius_from_a_fan_it_has_learned(
    world, method: str, radius_m: float
) -> None:
    """It learns the first fan from its event and keeps R from the second (the sphere
    is around the thinned cause voxels: up to half a thinning cell of slack)."""
    agent = make_agent(method, reasoner_latency_s=LATENCY_S)
    xs, _nus, obs = fly(world, agent, TWO_FANS)
    s = agent.summary()
    assert s["library"] and obs.outcome == "goal", obs.outcome
    gap = face_distance_m(xs, 21.0, 1.3).min()
    assert gap >= radius_m - 0.35, gap


def test_pro_active_avoid_passes_a_fan_whose_listed_clearance_would_close_the_aisle(
    world,
) -> None:
    """The lister gives a fan 2.5 m of clearance; around a fan at the rack face of a 3 m
    aisle that sphere leaves no room beside it. The keep-out shrinks to leave the
    robot's width free, so the robot passes instead of hovering until the time limit."""
    agent = make_agent("pro-active-avoid")
    _xs, _nus, obs = fly(world, agent, aisle([fan(12.0, 1.0, strength_mps=0.0)], goal_x=22.0))
    listed = agent.summary()["anticipative"]["listed"]
    assert any(e["clearance_m"] >= 2.5 for e in listed), listed
    assert obs.outcome == "goal", obs.outcome
