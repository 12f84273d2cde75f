"""Figures of one mission: the top-down trajectory over the map with the learned
disturbance fields as a heatmap, and ν(t) with θ and the detected events."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dfm2.disturbance import VoxelKernelField
from dfm2.eval.warehouse.mission import MissionRecord


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trajectory(
    path: Path,
    scenario: Any,
    record: MissionRecord,
    fields: Sequence[VoxelKernelField] = (),
    cell_m: float = 0.1,
) -> Path:
    """Top-down map, the flown trajectory coloured by ν and, where the agent learned
    fields, their predicted disturbance μ(x) at the flight height as a heatmap."""
    from dfm2.sim.drone.layout import plot_layout

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(12, 4.2), constrained_layout=True)
    plot_layout(ax, scenario, wind=not fields)
    if fields:
        sx, sy, _ = scenario.world.size_m
        xs, ys = np.arange(0.0, sx, cell_m), np.arange(0.0, sy, cell_m)
        gx, gy = np.meshgrid(xs, ys)
        z = float(np.median(record.position_m[:, 2]))
        pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1)
        mu = np.max([f.predict(pts) - f.offset_ for f in fields], axis=0).reshape(gx.shape)
        im = ax.pcolormesh(gx, gy, np.ma.masked_less(mu, 0.02), cmap="magma_r", alpha=0.75)
        fig.colorbar(im, ax=ax, label=f"learned disturbance μ − b at z = {z:.1f} m [m]", shrink=0.8)
    sc = ax.scatter(
        record.position_m[:, 0], record.position_m[:, 1], c=record.nu_m, s=4, cmap="viridis"
    )
    fig.colorbar(sc, ax=ax, label="ν: distance from the plan [m]", shrink=0.8)
    ax.set_title(f"{scenario.name}: {record.result.outcome} in {record.result.duration_s:.1f} s")
    ax.legend(loc="upper left", fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
