"""A top-down plot of a warehouse scenario, without a physics client.

:func:`plot_layout` draws the boxes, the hazards
with their jet footprints (wind speed at a given height) and start/goal on a
matplotlib axis; ``dfm2 scenario show`` and the demo and benchmark figures use it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.drone.bodies import scenario_boxes
from dfm2.sim.drone.scenario import Scenario


def wind_speed_grid(
    scenario: Scenario, height_m: float, cell_m: float = 0.1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xs (X,), ys (Y,), speed (Y, X) [m/s]) of the hazards' wind at ``height_m``."""
    from dfm2.sim.drone.wind import HazardWindField

    boxes, _ = scenario_boxes(scenario)
    field = HazardWindField(scenario.hazards, obstacles=BoxSet.from_boxes(boxes))
    sx, sy, _ = scenario.world.size_m
    xs = np.arange(0.0, sx + 1e-9, cell_m)
    ys = np.arange(0.0, sy + 1e-9, cell_m)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, float(height_m))], axis=1)
    speed = np.linalg.norm(field(0.0, pts), axis=1).reshape(gx.shape)
    return xs, ys, speed


def plot_layout(
    ax: Any,
    scenario: Scenario,
    *,
    height_m: float | None = None,
    wind: bool = True,
    hazard_labels: bool = True,
) -> None:
    """Draw the scenario top-down on ``ax``: boxes (racks dark, clutter light),
    hazards (red: active, grey: switched off), wind-speed footprint at ``height_m``
    (default: the start altitude) and start/goal."""
    from matplotlib.patches import Polygon

    boxes, labels = scenario_boxes(scenario)
    n_static = len(boxes) - len(scenario.hazards)
    corners = BoxSet.from_boxes(boxes).corners_xy()
    rack_labels = {r.label for r in scenario.world.racks} | {"wall"}
    for i, (poly, label) in enumerate(zip(corners, labels, strict=True)):
        if i >= n_static:
            color = "tab:red"
        elif label in rack_labels:
            color = "0.35"
        else:
            color = "0.75"
        ax.add_patch(Polygon(poly, closed=True, facecolor=color, edgecolor="none", zorder=1))
    z = scenario.robot.start_m[2] if height_m is None else height_m
    if wind and scenario.hazards:
        xs, ys, speed = wind_speed_grid(scenario, z)
        if speed.max() > 0.5:
            cs = ax.contourf(
                xs, ys, speed, levels=[0.5, 1.0, 2.0, 4.0, 8.0, 16.0], cmap="Blues", alpha=0.5
            )
            ax.figure.colorbar(cs, ax=ax, label=f"wind at z = {z:.1f} m [m/s]", shrink=0.8)
    for h in scenario.hazards:
        x, y = h.position_m[0], h.position_m[1]
        active = h.strength_mps > 0
        ax.plot(x, y, "^" if h.kind == "fan" else "s", color="red" if active else "0.5", zorder=3)
        if hazard_labels:
            ax.annotate(h.label, (x, y), fontsize=6, xytext=(3, 3), textcoords="offset points")
    sx_, sy_ = scenario.robot.start_m[:2]
    gx_, gy_ = scenario.robot.goal_m[:2]
    ax.plot(sx_, sy_, "go", zorder=4, label="start")
    ax.plot(gx_, gy_, "g*", ms=12, zorder=4, label="goal")
    ax.set_xlim(0, scenario.world.size_m[0])
    ax.set_ylim(0, scenario.world.size_m[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
