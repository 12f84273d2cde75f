"""Figures of a benchmark run: one bar chart per metric, example trajectories."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dfm2.eval.common.figures import plot_metric_bars

METRICS = (
    ("survival_pct", "survival (%)"),
    ("arrival_time_s", "arrival time (s)"),
    ("path_length_m", "path length (m)"),
    ("cum_disturbance_m", "cumulative disturbance (m)"),
    ("norm_cum_disturbance_cm", "normalised cum. disturbance (cm)"),
)


def plot_bench(directory: Path, results: Sequence[Any], summary: dict[str, Any]) -> list[Path]:
    """Write metrics.png and trajectories.png into ``directory``; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics_png = plot_metric_bars(directory / "metrics.png", summary, METRICS)

    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    first = min((r.trial for r in results), default=0)
    for r in results:
        if r.trial == first and r.trajectory_xy:
            xy = np.asarray(r.trajectory_xy)
            style = "-" if r.success else ":"
            ax.plot(xy[:, 0], xy[:, 1], style, label=f"{r.method} ({r.outcome})")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"trial {first}: trajectories per method")
    ax.legend(fontsize=7)
    ax.set_aspect("equal", adjustable="datalim")
    traj_png = directory / "trajectories.png"
    fig.savefig(traj_png, dpi=100)
    plt.close(fig)
    return [metrics_png, traj_png]
