"""Figures every benchmark run draws: one bar chart per metric over the methods."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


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
