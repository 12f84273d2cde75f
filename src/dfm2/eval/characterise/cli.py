"""``dfm2 characterise``: characterise a synthetic fan-like disturbance with the math core.

No simulator needed: this exercises the slow loop's learning step on a known
ground truth in about a second: a fan face of voxels disturbs the robot, the robot
flies two straight passes past it, and the :class:`VoxelKernelField` recovers the
shape (ℓxy, ℓz), the intensity (A, b) and their uncertainty from those samples.
It then transfers the learned field to a second fan instance and refines it online
with a handful of samples there — the "don't fool me twice" step. Results, the
resolved configuration and a figure of the field are written to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from dfm2._checks import check_count, check_positive
from dfm2._files import check_output_dir, write_text_atomic
from dfm2._text import literal
from dfm2.disturbance import KernelFieldConfig, VoxelKernelField
from dfm2.eval.characterise.synthetic import (
    SyntheticFanConfig,
    SyntheticFanData,
    fan_voxel_centers,
    sample_passes,
    truth_mean,
)

# A fan whose peak pushes the tracking error to ~0.8 m over a 5 cm noise floor,
# measured with 2 cm noise: the magnitudes a small quadrotor sees near a floor fan.
DEMO_FAN = SyntheticFanConfig(intensity=0.06, offset=0.05, noise_std=0.02)
SECOND_FAN_SHIFT_M = np.array([0.0, 6.0, 0.0])
# --samples-per-pass at most: the fit holds ~2.6 kB per sample, so 100 000 per pass
# is ~0.5 GB and ~10 s; 1e8 would ask for 500 GB.
MAX_SAMPLES_PER_PASS = 100_000


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``dfm2 characterise`` to the CLI."""
    p = subparsers.add_parser(
        "characterise",
        help="characterise a synthetic fan-like disturbance (fit, uncertainty, transfer)",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    p.add_argument("--seed", type=int, default=1, help="random seed (>= 1)")
    p.add_argument(
        "--out", type=Path, default=Path("dfm2-out/characterise"), help="output directory"
    )
    p.add_argument("--noise-std", type=float, default=DEMO_FAN.noise_std, help="noise std [m]")
    p.add_argument(
        "--samples-per-pass", type=int, default=DEMO_FAN.samples_per_pass, help="samples per pass"
    )
    p.add_argument("--no-figure", action="store_true", help="skip writing the PNG figure")
    p.set_defaults(func=_run_cli)


def _run_cli(args: argparse.Namespace) -> int:
    if args.seed < 1:
        raise ValueError(f"--seed: must be >= 1, got {args.seed}")
    check_positive(args.noise_std, "--noise-std")
    check_count(
        args.samples_per_pass,
        "--samples-per-pass",
        low=2,
        high=MAX_SAMPLES_PER_PASS,
        limit="MAX_SAMPLES_PER_PASS",
    )
    check_output_dir(args.out, "--out")
    fan = replace(DEMO_FAN, noise_std=args.noise_std, samples_per_pass=args.samples_per_pass)
    result = run_demo(fan, seed=args.seed, out_dir=args.out, figure=not args.no_figure)
    _print_report(result, Console())
    return 0


def run_demo(
    fan: SyntheticFanConfig = DEMO_FAN,
    *,
    seed: int = 1,
    out_dir: Path | None = None,
    figure: bool = True,
    field_config: KernelFieldConfig | None = None,
) -> dict[str, Any]:
    """Fit, evaluate and transfer; returns the result dict also written to ``out_dir``."""
    rng = np.random.default_rng(seed)
    field_config = field_config or KernelFieldConfig()
    data = sample_passes(fan, rng)

    t0 = time.perf_counter()
    field = VoxelKernelField(field_config).fit(data.centers_m, data.X_m, data.d)
    fit_ms = (time.perf_counter() - t0) * 1e3

    X_test = rng.uniform([0.2, -2.5, 1.0], [1.5, 2.5, 2.2], size=(500, 3))
    rmse = float(np.sqrt(np.mean((field.predict(X_test) - truth_mean(fan, X_test)) ** 2)))
    _, std_face = field.predict(np.array([fan.face_center_m]), return_std=True)
    _, std_far = field.predict(np.array([[30.0, 30.0, 1.5]]), return_std=True)

    # A second fan of the same class elsewhere is recognised on sight: it inherits
    # shape and intensity posterior, predicts before any sample is taken there,
    # then refines online with five samples flown past it.
    second = field.transfer(data.centers_m + SECOND_FAN_SHIFT_M)
    X_second = X_test + SECOND_FAN_SHIFT_M
    truth_second = truth_mean(fan, X_test)
    rmse_on_sight = float(np.sqrt(np.mean((second.predict(X_second) - truth_second) ** 2)))
    X_new = data.X_m[5:40:8] + SECOND_FAN_SHIFT_M
    d_new = truth_mean(fan, X_new - SECOND_FAN_SHIFT_M) + rng.normal(0, fan.noise_std, 5)
    second.partial_fit(X_new, d_new)
    rmse_online = float(np.sqrt(np.mean((second.predict(X_second) - truth_second) ** 2)))

    truth = {
        "length_scale_xy_m": fan.length_scale_xy_m,
        "length_scale_z_m": fan.length_scale_z_m,
        "intensity": fan.intensity,
        "offset": fan.offset,
        "noise_std": fan.noise_std,
    }
    fitted = {
        "length_scale_xy_m": field.length_scale_xy_,
        "length_scale_z_m": field.length_scale_z_,
        "intensity": field.intensity_,
        "offset": field.offset_,
        "noise_std": float(np.sqrt(field.noise_var_)),
    }
    result: dict[str, Any] = {
        "seed": seed,
        "n_samples": len(data.d),
        "n_voxels": len(data.centers_m),
        "truth": truth,
        "fitted": fitted,
        "intensity_std": float(np.sqrt(field.weight_cov_[0, 0])),
        "fit_ms": fit_ms,
        "heldout_rmse": rmse,
        "std_at_fan_face": float(std_face[0]),
        "std_far_away": float(std_far[0]),
        "transfer": {
            "heldout_rmse_on_sight": rmse_on_sight,
            "heldout_rmse_after_5_samples": rmse_online,
            "n_samples": second.n_samples_,
        },
        "config": {"fan": fan.to_dict(), "field": asdict(field_config)},
    }
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out_dir / "results.json", json.dumps(result, indent=2))
        if figure:
            result["figure"] = str(_plot(field, data, out_dir / "field.png"))
    return result


def _print_report(result: dict[str, Any], console: Console) -> None:
    table = Table(title=f"Synthetic fan characterisation (seed {result['seed']})")
    for col in ("parameter", "truth", "fitted", "rel. error"):
        table.add_column(col, justify="right" if col != "parameter" else "left")
    for key, truth in result["truth"].items():
        fit = result["fitted"][key]
        table.add_row(key, f"{truth:.4g}", f"{fit:.4g}", f"{abs(fit - truth) / abs(truth):.1%}")
    console.print(table)
    tr = result["transfer"]
    console.print(
        f"{result['n_samples']} samples on 2 passes, {result['n_voxels']} voxels, "
        f"fit {result['fit_ms']:.1f} ms, held-out RMSE vs truth {result['heldout_rmse']:.4f}\n"
        f"predictive std: {result['std_at_fan_face']:.3f} on the unvisited fan face, "
        f"{result['std_far_away']:.4f} far away (σn = {result['fitted']['noise_std']:.4f})\n"
        f"second fan {SECOND_FAN_SHIFT_M[1]:.0f} m away, recognised on sight: held-out RMSE "
        f"{tr['heldout_rmse_on_sight']:.4f} before any sample there, "
        f"{tr['heldout_rmse_after_5_samples']:.4f} after 5 online samples (N = {tr['n_samples']})"
    )
    if "figure" in result:
        console.print(literal(f"figure: {result['figure']}"))


def _plot(field: VoxelKernelField, data: SyntheticFanData, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fan = data.config
    z0 = fan.face_center_m[2]
    xs, ys = np.linspace(-1.5, 2.5, 81), np.linspace(-3.0, 3.0, 121)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    top = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z0)], axis=1)
    mean, std = field.predict(top, return_std=True)
    zs = np.linspace(0.0, 3.0, 61)
    sx, sz = np.meshgrid(xs, zs, indexing="ij")
    side = np.stack([sx.ravel(), np.zeros(sx.size), sz.ravel()], axis=1)
    centers = fan_voxel_centers(fan)

    fig, axes = plt.subplots(2, 2, figsize=(11, 9), constrained_layout=True)
    panels = [
        (axes[0, 0], gx, gy, truth_mean(fan, top), f"truth f(x) at z = {z0:.1f} m", "x", "y"),
        (axes[0, 1], gx, gy, mean, "fitted mean μ(x)", "x", "y"),
        (axes[1, 0], gx, gy, std, "predictive std σ(x) (uncertainty)", "x", "y"),
        (axes[1, 1], sx, sz, field.predict(side), "fitted mean, side view y = 0", "x", "z"),
    ]
    for ax, a, b, values, title, xl, yl in panels:
        im = ax.pcolormesh(a, b, values.reshape(a.shape), shading="auto", cmap="magma")
        fig.colorbar(im, ax=ax, label="std [m]" if values is std else "tracking error [m]")
        ax.set_title(title)
        ax.set_xlabel(f"{xl} [m]")
        ax.set_ylabel(f"{yl} [m]")
        col = {"x": 0, "y": 1, "z": 2}
        ax.scatter(centers[:, col[xl]], centers[:, col[yl]], s=8, c="cyan", label="cause voxels")
        if yl == "y":
            ax.plot(data.X_m[:, 0], data.X_m[:, 1], "w.", ms=3, label="samples")
    axes[0, 1].legend(loc="lower right", fontsize=8)
    fig.suptitle(
        f"VoxelKernelField: ℓxy={field.length_scale_xy_:.2f} m, ℓz={field.length_scale_z_:.2f} m,"
        f" A={field.intensity_:.3f}, b={field.offset_:.3f}"
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
