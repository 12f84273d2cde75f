"""Figures every run draws: one bar chart per metric over the methods (benchmarks), ν(t)
with θ and the events (a mission, online or replayed)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray


class SignalTrace(Protocol):
    """A run's ν(t): t_s (N,) [s], nu_m (N,) [m]."""

    t_s: NDArray[np.float64]
    nu_m: NDArray[np.float64]


def plot_metric_bars(
    path: Path,
    summary: dict[str, Any],
    metrics: Sequence[tuple[str, str]],
    *,
    panel_in: tuple[float, float] = (4.0, 3.6),
    colors: Mapping[str, str] | None = None,
    rotate_names: bool = True,
    title: str | None = None,
) -> Path:
    """Write one panel per (summary key, title) of ``metrics`` to ``path``: each
    method's value (a number, or {"mean", "std"} drawn with its std as error bar);
    ``colors`` per method (default blue), ``panel_in`` (width, height) [in]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(summary["methods"])
    width, height = panel_in
    fig, axes = plt.subplots(
        1, len(metrics), figsize=(width * len(metrics), height), constrained_layout=True
    )
    for ax, (key, panel_title) in zip(axes, metrics, strict=True):
        vals = [summary["methods"][m][key] for m in methods]
        means = [v if isinstance(v, float) else v["mean"] for v in vals]
        errs = [0.0 if isinstance(v, float) else v["std"] for v in vals]
        bar_colors = [(colors or {}).get(m, "tab:gray" if colors else "tab:blue") for m in methods]
        ax.bar(range(len(methods)), means, yerr=errs, capsize=3, color=bar_colors)
        if rotate_names:
            ax.set_xticks(range(len(methods)), methods, rotation=45, ha="right", fontsize=8)
        else:
            ax.set_xticks(range(len(methods)), methods, fontsize=9)
        ax.set_title(panel_title, fontsize=10)
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_sweep(
    path: Path,
    summaries: Mapping[str, dict[str, Any]],
    metrics: Sequence[tuple[str, str]],
    *,
    xlabel: str,
    title: str | None = None,
) -> Path:
    """One panel per (summary key, title) of ``metrics``, one line per method over the
    runs of ``summaries`` (x label → a run's summary, in order): the robustness of
    every method to one setting, e.g. the perception preset."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = list(summaries)
    methods = list(dict.fromkeys(m for s in summaries.values() for m in s["methods"]))
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.6 * len(metrics), 3.8), squeeze=False)
    for ax, (key, panel_title) in zip(axes[0], metrics, strict=True):
        if not any(key in v for s in summaries.values() for v in s["methods"].values()):
            plt.close(fig)
            raise KeyError(f"{key}: no method of any run has this metric")
        for m in methods:
            vals = [summaries[x]["methods"].get(m, {}).get(key) for x in xs]
            ys = [
                float("nan") if v is None else v if isinstance(v, float) else v["mean"]
                for v in vals
            ]
            ax.plot(range(len(xs)), ys, marker="o", label=m)
        ax.set_xticks(range(len(xs)), xs)
        ax.set_xlabel(xlabel)
        ax.set_title(panel_title, fontsize=10)
    axes[0, -1].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_signal(path: Path, record: SignalTrace, summary: dict[str, Any]) -> Path:
    """ν(t) of a run (``record.t_s``, ``record.nu_m``) with the calibrated θ and the
    events' onset–offset spans of an agent ``summary``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 3.2), constrained_layout=True)
    ax.plot(record.t_s, record.nu_m, lw=1.0, label="ν(t)")
    theta = summary.get("theta_m")
    if theta is not None:
        ax.axhline(theta, color="tab:red", ls="--", lw=1.0, label=f"θ = {theta:.3f} m")
    for i, ev in enumerate(summary.get("events", [])):
        ax.axvspan(
            ev["onset_s"],
            ev["offset_s"],
            color="tab:orange",
            alpha=0.3,
            label="events" if i == 0 else None,
        )
        cause = ev.get("cause")
        if cause:
            ax.annotate(cause, (ev["onset_s"], ev["peak_nu"]), fontsize=7)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("ν [m]")
    ax.legend(fontsize=8, loc="upper right")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
