"""DWA local planner: closed-loop corridor runs with a kinematic unicycle, limits,
the hazard term, the blocked fallback, the scan helper and input checks."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from dfm2.disturbance import VoxelKernelField
from dfm2.planning import DWAConfig, DWAPlanner, FieldHazardCost, SumCost, scan_to_points

RADIUS = DWAConfig().robot_radius_m
MAX_RANGE_M = 4.0
BEAMS = np.linspace(-np.pi, np.pi, 180, endpoint=False)

# 2.5 m wide corridors as wall segments (W, 2, 2) [m]
STRAIGHT = np.array(
    [
        [[-1.0, -1.25], [12.0, -1.25]],
        [[-1.0, 1.25], [12.0, 1.25]],
        [[-1.0, -1.25], [-1.0, 1.25]],
        [[12.0, -1.25], [12.0, 1.25]],
    ]
)
L_SHAPE = np.array(
    [
        [[-1.0, -1.25], [7.25, -1.25]],  # outer
        [[7.25, -1.25], [7.25, 8.0]],
        [[-1.0, 1.25], [4.75, 1.25]],  # inner
        [[4.75, 1.25], [4.75, 8.0]],
        [[-1.0, -1.25], [-1.0, 1.25]],  # ends
        [[4.75, 8.0], [7.25, 8.0]],
    ]
)
L_REFERENCE = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 6.0]])


def dense_points(walls: np.ndarray, spacing_m: float = 0.05) -> np.ndarray:
    """(M, 2) points every ``spacing_m`` along the wall segments."""
    out = []
    for p, q in walls:
        n = int(np.ceil(np.linalg.norm(q - p) / spacing_m)) + 1
        out.append(p + np.linspace(0.0, 1.0, n)[:, None] * (q - p))
    return np.concatenate(out)


def wall_distance(walls: np.ndarray, xy: np.ndarray) -> float:
    """Exact distance [m] from a point (2,) to the nearest wall segment."""
    p, e = walls[:, 0], walls[:, 1] - walls[:, 0]
    u = np.clip(np.einsum("wk,wk->w", xy - p, e) / np.einsum("wk,wk->w", e, e), 0.0, 1.0)
    return float(np.min(np.linalg.norm(p + u[:, None] * e - xy, axis=1)))


def ray_cast(walls: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(B,) ranges [m] of the beams BEAMS from pose against the walls; max range when
    nothing is hit (as a real scanner reports)."""
    d = np.column_stack([np.cos(pose[2] + BEAMS), np.sin(pose[2] + BEAMS)])  # (B, 2)
    p, e = walls[:, 0], walls[:, 1] - walls[:, 0]  # (W, 2)
    rel = p - pose[:2]  # (W, 2)

    def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]

    with np.errstate(divide="ignore", invalid="ignore"):
        den = cross(d[:, None, :], e[None])  # (B, W)
        t = cross(rel[None], e[None]) / den
        u = cross(rel[None], d[:, None, :]) / den
    t = np.where((np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf)
    return np.minimum(t.min(axis=1), MAX_RANGE_M)


@dataclass
class Run:
    poses: list[np.ndarray] = field(default_factory=list)
    commands: list[np.ndarray] = field(default_factory=list)
    velocities: list[np.ndarray] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)

    @property
    def xy(self) -> np.ndarray:
        return np.array(self.poses)[:, :2]


def drive(
    planner: DWAPlanner,
    walls: np.ndarray,
    start: tuple[float, float, float],
    goal: tuple[float, float],
    *,
    reference: np.ndarray | None = None,
    hazard: object = None,
    scan: bool = True,
    max_steps: int = 400,
) -> Run:
    """Kinematic unicycle (exact Euler substeps) driven by the planner until it stops
    at the goal; the command is applied with the config's velocity/accel limits."""
    c = planner.config
    pose, vel, run = np.array(start, dtype=float), np.zeros(2), Run()
    points = dense_points(walls)
    for _ in range(max_steps):
        run.poses.append(pose.copy())
        obs = (
            scan_to_points(ray_cast(walls, pose), BEAMS, pose, MAX_RANGE_M)
            if scan
            else points[np.linalg.norm(points - pose[:2], axis=1) < MAX_RANGE_M]
        )
        plan = planner.plan(pose, vel, goal, obs, hazard_cost=hazard, reference_xy=reference)
        run.statuses.append(plan.status)
        run.velocities.append(vel.copy())
        run.commands.append(plan.command_vw.copy())
        if plan.status == "reached" and np.allclose(vel, 0.0):
            break
        new = plan.command_vw.copy()
        new[0] = np.clip(
            new[0], vel[0] - c.max_accel_mps2 * c.dt_s, vel[0] + c.max_accel_mps2 * c.dt_s
        )
        new[1] = np.clip(
            new[1], vel[1] - c.max_yaw_accel_rps2 * c.dt_s, vel[1] + c.max_yaw_accel_rps2 * c.dt_s
        )
        vel = new
        for _ in range(10):
            h = c.dt_s / 10
            pose = pose + h * np.array([vel[0] * np.cos(pose[2]), vel[0] * np.sin(pose[2]), vel[1]])
    return run


def assert_safe_arrival(run: Run, walls: np.ndarray, goal: tuple[float, float]) -> None:
    assert run.statuses[-1] == "reached", f"did not arrive: ended at {run.poses[-1]}"
    assert np.linalg.norm(run.xy[-1] - goal) < 0.25
    clearance = [wall_distance(walls, xy) for xy in run.xy]
    assert min(clearance) > RADIUS, f"collided: min wall distance {min(clearance):.3f} m"
    assert "blocked" not in run.statuses


@pytest.fixture(scope="module")
def planner() -> DWAPlanner:
    return DWAPlanner(DWAConfig())


def test_reaches_goal_in_straight_corridor_without_collision(planner: DWAPlanner) -> None:
    run = drive(planner, STRAIGHT, (0.0, 0.3, 0.4), (10.0, 0.0), scan=False)
    assert_safe_arrival(run, STRAIGHT, (10.0, 0.0))
    assert len(run.poses) < 260  # 10 m at ≤ 0.6 m/s: ~17 s plus the final approach


@pytest.fixture(scope="module")
def l_run(planner: DWAPlanner) -> Run:
    return drive(planner, L_SHAPE, (0.0, 0.0, 0.0), (6.0, 6.0), reference=L_REFERENCE)


def test_reaches_goal_around_l_corner_from_laser_scan(l_run: Run) -> None:
    assert_safe_arrival(l_run, L_SHAPE, (6.0, 6.0))


def test_reaches_goal_around_l_corner_without_reference(planner: DWAPlanner) -> None:
    run = drive(planner, L_SHAPE, (0.0, 0.0, 0.0), (6.0, 6.0))  # aims straight at the goal
    assert_safe_arrival(run, L_SHAPE, (6.0, 6.0))


def test_commands_respect_velocity_and_acceleration_limits(planner: DWAPlanner, l_run: Run) -> None:
    c = planner.config
    run = l_run
    cmd, vel = np.array(run.commands), np.array(run.velocities)
    eps = 1e-9
    assert np.all(cmd[:, 0] <= c.max_speed_mps + eps) and np.all(cmd[:, 0] >= c.min_speed_mps - eps)
    assert np.all(np.abs(cmd[:, 1]) <= c.max_yaw_rate_rps + eps)
    assert np.all(np.abs(cmd[:, 0] - vel[:, 0]) <= c.max_accel_mps2 * c.dt_s + eps)
    assert np.all(np.abs(cmd[:, 1] - vel[:, 1]) <= c.max_yaw_accel_rps2 * c.dt_s + eps)
    assert cmd[:, 0].max() > 0.9 * c.max_speed_mps  # it does use the speed it has


# ----------------------------------------------------------------------- hazard
HAZARD_CENTRES = np.array([[x, 0.5, 0.5] for x in (4.7, 5.0, 5.3)])  # beside the path
STRAIGHT_REFERENCE = np.array([[0.0, 0.0], [10.0, 0.0]])


@pytest.fixture(scope="module")
def hazard_field() -> VoxelKernelField:
    """A field fitted to d = φ_ker + 0.05 + noise around three voxels at y = 0.5 m."""
    rng = np.random.default_rng(0)
    X = np.column_stack(
        [rng.uniform(3, 7, 300), rng.uniform(-1.2, 1.2, 300), rng.uniform(0.2, 0.8, 300)]
    )
    q = np.sum((X[:, None, :] - HAZARD_CENTRES[None]) ** 2, axis=2) / 0.5**2
    d = np.exp(-0.5 * q).sum(axis=1) + 0.05 + 0.01 * rng.standard_normal(len(X))
    return VoxelKernelField(fixed_length_scales_m=(0.5, 0.5)).fit(HAZARD_CENTRES, X, d)


def _closest_to_hazard(run: Run) -> float:
    return float(np.min(np.linalg.norm(run.xy[:, None] - HAZARD_CENTRES[None, :, :2], axis=2)))


@pytest.fixture(scope="module")
def base_run(planner: DWAPlanner) -> Run:
    return drive(planner, STRAIGHT, (0.0, 0.0, 0.0), (10.0, 0.0), reference=STRAIGHT_REFERENCE)


@pytest.mark.parametrize("to_target", [True, False], ids=["to-target", "rollout-mean"])
def test_learned_field_pushes_the_robot_away_and_it_still_arrives(
    hazard_field: VoxelKernelField, base_run: Run, to_target: bool
) -> None:
    planner = DWAPlanner(DWAConfig(hazard_to_target=to_target))
    base = base_run
    hazard = SumCost([FieldHazardCost([hazard_field])])  # any HazardCost works
    run = drive(
        planner, STRAIGHT, (0.0, 0.0, 0.0), (10.0, 0.0), reference=STRAIGHT_REFERENCE, hazard=hazard
    )
    assert_safe_arrival(base, STRAIGHT, (10.0, 0.0))
    assert_safe_arrival(run, STRAIGHT, (10.0, 0.0))
    assert _closest_to_hazard(base) == pytest.approx(0.5, abs=0.03)  # drives the centre line
    assert _closest_to_hazard(run) > _closest_to_hazard(base) + 0.2
    assert run.xy[:, 1].min() < -0.25  # swerved to the far side...
    assert abs(run.xy[-1, 1]) < 0.2  # ...and came back


def test_strong_hazard_on_the_path_does_not_stall_the_robot(hazard_field: VoxelKernelField) -> None:
    # the field moved onto the path and weighed heavily: stopping in front of it
    # avoids no exposure (the line to the target still crosses it), so it drives around
    on_path = FieldHazardCost([hazard_field.transfer(HAZARD_CENTRES - [0.0, 0.35, 0.0])])
    planner = DWAPlanner(DWAConfig(w_hazard=10.0))
    run = drive(
        planner,
        STRAIGHT,
        (0.0, 0.0, 0.0),
        (10.0, 0.0),
        reference=STRAIGHT_REFERENCE,
        hazard=on_path,
    )
    assert_safe_arrival(run, STRAIGHT, (10.0, 0.0))
    assert np.abs(run.xy[(run.xy[:, 0] > 4.7) & (run.xy[:, 0] < 5.3), 1]).min() > 0.4


def test_hazard_weight_zero_ignores_the_field(hazard_field: VoxelKernelField) -> None:
    planner = DWAPlanner(DWAConfig(w_hazard=0.0))
    pose, vel = np.array([3.5, 0.0, 0.0]), np.array([0.6, 0.0])
    walls = dense_points(STRAIGHT)
    a = planner.plan(pose, vel, (10.0, 0.0), walls, reference_xy=STRAIGHT_REFERENCE)
    b = planner.plan(
        pose, vel, (10.0, 0.0), walls, FieldHazardCost([hazard_field]), STRAIGHT_REFERENCE
    )
    np.testing.assert_array_equal(a.command_vw, b.command_vw)
    assert np.all(b.terms["hazard"] > 0)  # evaluated (for inspection), just not weighed


def test_infinite_hazard_forbids_rollouts_through_it() -> None:
    from dfm2.planning import SphereKeepOutCost

    centre = np.array([0.8, 0.1])
    keep_out = SphereKeepOutCost([[*centre, 0.5]], 0.3, inside_cost=np.inf)
    plan = DWAPlanner().plan((0.0, 0.0, 0.0), (0.3, 0.0), (5.0, 0.0), np.zeros((0, 2)), keep_out)
    assert plan.status == "ok"
    through = np.linalg.norm(plan.rollouts[:, 1:, :2] - centre, axis=2).min(axis=1) < 0.3
    assert through.any() and not through.all()
    assert not plan.feasible[through].any() and plan.feasible[~through].all()
    assert np.all(np.isinf(plan.total_cost[through]))
    assert np.linalg.norm(plan.rollout[:, :2] - centre, axis=1).min() >= 0.3


# ---------------------------------------------------------------- single cycles
def test_plan_exposes_every_candidate(planner: DWAPlanner) -> None:
    c = planner.config
    plan = planner.plan((0.0, 0.0, 0.0), (0.3, 0.0), (5.0, 0.0), dense_points(STRAIGHT))
    S, T = c.v_samples * c.w_samples, len(c.times_s)
    assert plan.candidates_vw.shape == (S, 2) and plan.rollouts.shape == (S, T, 3)
    assert plan.feasible.shape == plan.clearance_m.shape == plan.total_cost.shape == (S,)
    assert set(plan.terms) == {"heading", "goal", "clearance", "speed", "path", "hazard"}
    assert plan.index == int(np.argmin(plan.total_cost))
    np.testing.assert_array_equal(plan.rollout, plan.rollouts[plan.index])
    np.testing.assert_array_equal(plan.command_vw, plan.candidates_vw[plan.index])
    np.testing.assert_allclose(plan.rollouts[:, 0], np.tile([0.0, 0.0, 0.0], (S, 1)))
    assert plan.costs["total"] == pytest.approx(plan.total_cost[plan.index])
    # exact arcs: every turning rollout stays on its circle of radius v / w
    v, w = plan.candidates_vw[:, 0], plan.candidates_vw[:, 1]
    turning = np.abs(w) > 1e-6
    radius = v[turning] / w[turning]
    centre = np.column_stack([np.zeros_like(radius), radius])  # from pose (0, 0, 0)
    r = np.linalg.norm(plan.rollouts[turning, :, :2] - centre[:, None], axis=2)
    np.testing.assert_allclose(r, np.abs(radius)[:, None] * np.ones_like(r), atol=1e-9)
    np.testing.assert_allclose(plan.rollouts[:, -1, 2], w * c.horizon_s, atol=1e-12)
    p = plan.to_plan(12.0, height_m=0.3)
    assert p.positions_m.shape == (T, 3) and np.all(p.positions_m[:, 2] == 0.3)
    np.testing.assert_allclose(p.position_at(12.0 + c.horizon_s)[:2], plan.rollout[-1, :2])
    assert p.status == "ok" and p.primitive_index == plan.index


def test_blocked_when_every_rollout_collides() -> None:
    # driving at full speed toward a wall 0.45 m ahead: even braking hard collides
    wall = np.column_stack([np.full(41, 0.45), np.linspace(-1.0, 1.0, 41)])
    planner = DWAPlanner()
    c = planner.config
    plan = planner.plan((0.0, 0.0, 0.0), (0.6, 0.0), (5.0, 0.2), wall)
    assert plan.blocked and plan.status == "blocked" and planner.last_status == "blocked"
    assert not plan.feasible.any() and np.all(np.isinf(plan.total_cost)) and plan.index == -1
    v, w = plan.command_vw
    assert v == pytest.approx(0.6 - c.max_accel_mps2 * c.dt_s)  # brakes as hard as it can
    assert w == pytest.approx(c.max_yaw_accel_rps2 * c.dt_s)  # turning toward the goal side
    assert plan.costs == {} and plan.to_plan(0.0).status == "stop"
    # at rest at the margin the robot may still rotate in place (toward a goal on its left)
    plan = planner.plan((0.2, 0.0, 0.0), (0.0, 0.0), (0.2, 5.0), wall)
    assert plan.status == "ok" and plan.command_vw[0] == 0.0 and plan.command_vw[1] > 0


def test_rotates_in_place_when_boxed_in_and_stops_at_the_goal() -> None:
    ring = 0.3 * np.column_stack(
        [np.cos(np.linspace(0, 2 * np.pi, 60)), np.sin(np.linspace(0, 2 * np.pi, 60))]
    )
    planner = DWAPlanner()
    plan = planner.plan((0.0, 0.0, 0.0), (0.0, 0.0), (0.0, -3.0), ring)
    assert plan.status == "ok" and plan.command_vw[0] == 0.0 and plan.command_vw[1] < 0
    plan = planner.plan((2.95, 1.0, 1.0), (0.3, 0.5), (3.0, 1.0), np.zeros((0, 2)))
    assert plan.status == "reached" and plan.index == -1
    c = planner.config
    np.testing.assert_allclose(plan.command_vw, [0.3 - c.max_accel_mps2 * c.dt_s, 0.5 - 0.3])


def test_robot_inside_the_margin_may_only_move_away(planner: DWAPlanner) -> None:
    wall = np.column_stack([np.linspace(-2, 2, 81), np.full(81, 0.22)])  # 0.22 m < 0.25 m
    plan = planner.plan((0.0, 0.0, 0.0), (0.0, 0.0), (3.0, 0.0), wall)
    assert plan.status == "ok"
    assert np.all(plan.clearance_m[plan.feasible] >= 0.22 - 1e-9)
    assert np.any(plan.clearance_m < 0.22) and not plan.feasible[plan.clearance_m < 0.22].any()


# ------------------------------------------------------------------- laser scan
def test_scan_to_points_skips_missing_returns_and_lands_in_world_frame() -> None:
    ranges = np.array([1.0, np.inf, np.nan, 4.0, 5.0, 2.0, 0.0])
    angles = np.array([0.0, 0.1, 0.2, 0.3, 0.4, np.pi / 2, 1.0])
    pts = scan_to_points(ranges, angles, (1.0, 2.0, np.pi / 2), max_range_m=4.0)
    np.testing.assert_allclose(pts, [[1.0, 3.0], [-1.0, 2.0]], atol=1e-12)
    assert scan_to_points([], [], (0, 0, 0), 4.0).shape == (0, 2)
    # a scan of the straight corridor lies on its walls
    pose = np.array([2.0, 0.3, 0.7])
    pts = scan_to_points(ray_cast(STRAIGHT, pose), BEAMS, pose, MAX_RANGE_M)
    assert len(pts) > 50
    assert max(wall_distance(STRAIGHT, p) for p in pts) < 1e-9


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"ranges_m": [1.0, -0.5]}, "ranges_m"),
        ({"ranges_m": [[1.0, 2.0]]}, "ranges_m"),
        ({"angles_rad": [0.0, np.nan]}, "angles_rad"),
        ({"angles_rad": [0.0]}, "angles_rad"),
        ({"pose_xy_yaw": [0.0, np.nan, 0.0]}, "pose_xy_yaw"),
        ({"pose_xy_yaw": [0.0, 0.0]}, "pose_xy_yaw"),
        ({"max_range_m": 0.0}, "max_range_m"),
        ({"min_range_m": 5.0}, "min_range_m"),
    ],
)
def test_scan_to_points_rejects_bad_input(kwargs: dict, name: str) -> None:
    args = {
        "ranges_m": [1.0, 2.0],
        "angles_rad": [0.0, 1.0],
        "pose_xy_yaw": [0, 0, 0],
        "max_range_m": 4.0,
    }
    with pytest.raises(ValueError, match=f"^{name}"):
        scan_to_points(**{**args, **kwargs})


# ------------------------------------------------------------------ bad inputs
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"pose_xy_yaw": [0.0, np.nan, 0.0]}, "pose_xy_yaw"),
        ({"pose_xy_yaw": [0.0, 0.0]}, "pose_xy_yaw"),
        ({"velocity_vw": [0.1, 0.0, 0.0]}, "velocity_vw"),
        ({"velocity_vw": [np.inf, 0.0]}, "velocity_vw"),
        ({"goal_xy": [1.0, 2.0, 3.0]}, "goal_xy"),
        ({"obstacle_points_xy": [[1.0, 2.0, 0.0]]}, "obstacle_points_xy"),
        ({"obstacle_points_xy": [[1.0, np.nan]]}, "obstacle_points_xy"),
        ({"hazard_cost": object()}, "hazard_cost"),
        ({"reference_xy": [[0.0, 0.0]]}, "reference_xy"),
        ({"reference_xy": [[1.0, 1.0], [1.0, 1.0]]}, "reference_xy"),
    ],
)
def test_plan_rejects_bad_input(planner: DWAPlanner, kwargs: dict, name: str) -> None:
    args = {
        "pose_xy_yaw": [0.0, 0.0, 0.0],
        "velocity_vw": [0.0, 0.0],
        "goal_xy": [3.0, 0.0],
        "obstacle_points_xy": [[1.0, 1.0]],
    }
    with pytest.raises(ValueError, match=f"^{name}"):
        planner.plan(**{**args, **kwargs})


def test_plan_rejects_a_hazard_cost_of_the_wrong_shape(planner: DWAPlanner) -> None:
    class Bad:
        def cost(self, points: np.ndarray) -> np.ndarray:
            return np.zeros(3)

    with pytest.raises(ValueError, match="^hazard_cost"):
        planner.plan((0, 0, 0), (0, 0), (3, 0), np.zeros((0, 2)), Bad())


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"max_speed_mps": 0.0}, "max_speed_mps"),
        ({"min_speed_mps": 0.1}, "min_speed_mps"),
        ({"min_speed_mps": -1.0}, "min_speed_mps"),
        ({"dt_s": np.nan}, "dt_s"),
        ({"horizon_s": 0.05}, "horizon_s"),
        ({"v_samples": 1}, "v_samples"),
        ({"w_samples": 3.5}, "w_samples"),
        ({"w_hazard": -1.0}, "w_hazard"),
        ({"safety_margin_m": -0.1}, "safety_margin_m"),
        ({"hazard_height_m": np.inf}, "hazard_height_m"),
    ],
)
def test_config_rejects_bad_values(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=f"^{name}"):
        DWAConfig(**kwargs)
