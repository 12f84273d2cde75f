"""Step tests of the simulated quadrotor: the velocity response the planner models.

:func:`measure_step_response` hovers the drone in the demo aisle (hazards and clutter
removed), steps the world-frame velocity setpoint on one axis and identifies a
:class:`dfm2.planning.response.StepResponse` from the logged velocity. The planner's
default horizontal model (``dfm2.planning.response.QUADX_HORIZONTAL``) is this
measurement; ``benchmarks/identify_response.py`` repeats it and compares.
A real robot's table comes from its own log through
:meth:`StepResponse.from_step_test`.
"""

from __future__ import annotations

from dataclasses import replace
from importlib import resources

import numpy as np

from dfm2.planning.response import StepResponse
from dfm2.sim.drone.scenario_io import load_scenario
from dfm2.sim.drone.world import DroneWorld, DroneWorldConfig
from dfm2.types import VelocityCommand

__all__ = ["measure_step_response"]

_AXES = {"x": 0, "z": 2}


def measure_step_response(
    axis: str = "x",
    step_mps: float = 1.5,
    duration_s: float = 10.0,
    seed: int = 1,
    hover_s: float = 3.0,
    world_config: DroneWorldConfig | None = None,
) -> StepResponse:
    """Hover ``hover_s`` [s], then hold a ``step_mps`` setpoint on ``axis`` for
    ``duration_s`` [s] ("x" along the aisle; "z" up: keep a climb short, the room is
    6 m high); returns the identified response sampled at the world's step period."""
    if axis not in _AXES:
        raise ValueError(f"axis: expected one of {sorted(_AXES)}, got {axis!r}")
    scenario = load_scenario(str(resources.files("dfm2.sim.drone") / "data" / "demo_two_fans.toml"))
    scenario = replace(scenario, hazards=(), clutter=(), time_limit_s=hover_s + duration_s + 5.0)
    world = DroneWorld(world_config)
    try:
        obs = world.reset(scenario, seed=seed)
        while obs.t_s < hover_s - 1e-9:
            obs = world.step(VelocityCommand())
        t0, i = obs.t_s, _AXES[axis]
        setpoint = np.zeros(3)
        setpoint[i] = step_mps
        times, velocity = [0.0], [float(obs.state.velocity_mps[i])]
        while obs.t_s - t0 < duration_s - 1e-9:
            obs = world.step(VelocityCommand(*setpoint, 0.0))
            if obs.done:
                raise RuntimeError(f"step test ended early ({obs.outcome}) at t = {obs.t_s:.2f} s")
            times.append(obs.t_s - t0)
            velocity.append(float(obs.state.velocity_mps[i]))
    finally:
        world.close()
    source = (
        f"dfm2 simulator (PyFlyt QuadX), {axis} step {step_mps} m/s from hover, "
        f"{duration_s} s, seed {seed}"
    )
    dt = round(float(np.median(np.diff(times))), 6)
    return StepResponse.from_step_test(times, velocity, step_mps, dt_s=dt, source=source)
