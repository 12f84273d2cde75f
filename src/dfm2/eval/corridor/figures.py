"""Figures of a corridor benchmark run: metric bars, trajectories and Tr(Σ) of one trial."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dfm2.eval.common.figures import plot_metric_bars

METRICS = (
    ("inlier_ratio", "inlier ratio ↑"),
    ("cov_trace", "covariance trace Tr(Σ) ↓"),
    ("degradation_time_s", "degradation time (s) ↓"),
    ("success_pct", "success (%) ↑"),
)
_STYLE = {"dwa": "tab:orange", "dwa+dfm2": "tab:blue"}


def plot_corridor_bench(
    directory: Path, results: Sequence[Any], summary: dict[str, Any]
) -> list[Path]:
    """Write metrics.png (mean ± std per method), and for the last trial both methods
    completed trajectories.png (true paths over the corridor) and cov_trace.png
    (Tr(Σ) against θ); returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(summary["methods"])
    title = f"corridor benchmark: {summary['trials']} trials (successful: mean ± std)"
    bars = plot_metric_bars(
        directory / "metrics.png",
        summary,
        METRICS,
        panel_in=(3.6, 3.4),
        colors=_STYLE,
        rotate_names=False,
        title=title,
    )
    out = [bars]

    trial = _shown_trial(results, methods)
    if trial is None:
        return out
    rs = [r for r in results if r.trial == trial]
    from dfm2.eval.corridor.config import CorridorBenchConfig, trial_scenario
    from dfm2.sim.ground.corridor import corridor_geometry

    cfg = summary.get("config", {})

    bench_cfg = CorridorBenchConfig(
        **{k: (tuple(v) if isinstance(v, list) else v) for k, v in cfg.items()}
    )
    scenario, _ = trial_scenario(bench_cfg, trial)
    geo = corridor_geometry(scenario)
    fig, ax = plt.subplots(figsize=(7, 6), constrained_layout=True)
    light = iter([sum(s.rgb) > 1.5 for s in scenario.surfaces])  # surfaces in order
    for corners, kind in zip(geo.boxes.corners_xy(), geo.kinds, strict=True):
        color = {"wall": "0.6", "surface": "k", "torch": "red", "object": "0.8"}[kind]
        if kind == "surface" and next(light):
            color = "gold"
        ax.fill(corners[:, 0], corners[:, 1], color=color)
    for r in rs:
        xy = np.asarray(r.trajectory_xy)
        if len(xy):
            ax.plot(
                xy[:, 0], xy[:, 1], color=_STYLE.get(r.method), label=f"{r.method} ({r.outcome})"
            )
    ax.set_aspect("equal")
    title = f"trial {trial}: black / gold = dark / light sheet, red = torch"
    out.append(_finish(fig, ax, directory / "trajectories.png", title, ("x [m]", "y [m]")))

    fig, ax = plt.subplots(figsize=(8, 3.4), constrained_layout=True)
    for r in rs:
        tr = np.asarray(r.cov_trace_trace)
        ax.semilogy(0.2 * np.arange(len(tr)), tr, color=_STYLE.get(r.method), label=r.method)
    ax.axhline(rs[0].theta, color="k", ls="--", lw=1, label="θ (calibrated)")
    title = f"trial {trial}: pose covariance trace"
    out.append(_finish(fig, ax, directory / "cov_trace.png", title, ("t [s]", "Tr(Σ)")))
    return out


def _finish(fig: Any, ax: Any, path: Path, title: str, labels: tuple[str, str]) -> Path:
    """Label, title and legend on ``ax``, then save ``fig`` to ``path`` and close it."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _shown_trial(results: Sequence[Any], methods: list[str]) -> int | None:
    """The last trial every method completed (with a carried library: the most
    experienced one)."""
    trials = sorted({r.trial for r in results}, reverse=True)
    for t in trials:
        if all(any(r.trial == t and r.method == m and r.success for r in results) for m in methods):
            return t
    return trials[0] if trials else None
