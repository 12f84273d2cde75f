"""Speed and accuracy of the voxel kernel field (issue: foundation / math core).

Prints medians for
  * fit with N = 500 samples and |V| = 200 voxels            (target <= 50 ms)
  * predict 10 k points against 10 fields x 200 voxels       (target <= 20 ms)
  * partial_fit, one sample per call                         (target <= 50 us)
  * predict 10 k points against one field of 50 k voxels, all within reach of each
    other (5e8 pairs inside the cut-off): time and peak memory (target <= 1 GB),
    in a fresh process (skip with --skip-big: it takes about a minute)
and, on the same few-shot data (40 samples on two passes past a 20-voxel fan),
fit time and held-out RMSE against scikit-learn's GaussianProcessRegressor with an
anisotropic RBF + white-noise kernel, as ratios measured in this process.

Run:  .venv/bin/python benchmarks/bench_disturbance.py [--repeats 15] [--json] [--skip-big]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from rich.console import Console
from rich.table import Table

from dfm2.disturbance import VoxelKernelField
from dfm2.eval.characterise.synthetic import (
    SyntheticFanConfig,
    fan_voxel_centers,
    sample_passes,
    truth_mean,
)


def median_time_s(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn`` over ``repeats`` calls after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_fit(repeats: int) -> dict[str, float]:
    """A 200-voxel hazard (a 2 m x 4 m window face) and 500 samples on five passes."""
    cfg = SyntheticFanConfig(
        grid_y=10,
        grid_z=20,
        voxel_size_m=0.2,
        face_center_m=(0.0, 0.0, 2.5),
        intensity=0.01,
        noise_std=0.02,
        samples_per_pass=100,
        passes=((0.5, 1.5), (1.0, 2.5), (1.5, 3.5), (0.8, 2.0), (2.0, 3.0)),
    )
    data = sample_passes(cfg, np.random.default_rng(1))
    assert data.X_m.shape == (500, 3) and data.centers_m.shape == (200, 3)
    t = median_time_s(lambda: VoxelKernelField().fit(data.centers_m, data.X_m, data.d), repeats)
    return {"fit_N500_V200_ms": t * 1e3}


def _ten_fields(rng: np.random.Generator) -> list[VoxelKernelField]:
    base = VoxelKernelField().fit(
        *(lambda d: (d.centers_m, d.X_m, d.d))(
            sample_passes(SyntheticFanConfig(intensity=0.06, noise_std=0.02), rng)
        )
    )
    fields = []
    for _ in range(10):
        offset = rng.uniform([-20.0, -20.0, 0.0], [20.0, 20.0, 2.0])
        centers = offset + rng.uniform(-1.0, 1.0, size=(200, 3)) * [1.0, 1.0, 0.5]
        fields.append(base.transfer(centers))
    return fields


def bench_predict(repeats: int) -> dict[str, float]:
    """10 k query points over a 50 m x 50 m x 4 m warehouse, and 10 k within 3 m of one
    hazard (a planner's rollouts next to it); both against all 10 fields, with std."""
    rng = np.random.default_rng(2)
    fields = _ten_fields(rng)
    X_wide = rng.uniform([-25.0, -25.0, 0.0], [25.0, 25.0, 4.0], size=(10_000, 3))
    X_near = fields[0].centers_.mean(axis=0) + rng.uniform(-3.0, 3.0, size=(10_000, 3))

    def run(X: np.ndarray) -> None:
        for f in fields:
            f.predict(X, return_std=True)

    return {
        "predict_10k_x_10fields_warehouse_ms": median_time_s(lambda: run(X_wide), repeats) * 1e3,
        "predict_10k_x_10fields_near_one_ms": median_time_s(lambda: run(X_near), repeats) * 1e3,
    }


def bench_partial_fit(repeats: int) -> dict[str, float]:
    data = sample_passes(SyntheticFanConfig(), np.random.default_rng(3))
    field = VoxelKernelField().fit(data.centers_m, data.X_m, data.d)
    centers200 = np.random.default_rng(4).uniform(-1, 1, size=(200, 3))
    field = field.transfer(centers200)
    X = np.random.default_rng(5).uniform(-2, 2, size=(1000, 3))
    d = np.random.default_rng(6).normal(0.1, 0.02, 1000)
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(1000):
            field.partial_fit(X[i : i + 1], d[i : i + 1])
        per_call.append((time.perf_counter() - t0) / 1000)
    return {"partial_fit_per_sample_us": float(np.median(per_call)) * 1e6}


def _big_predict(n_voxels: int, n_points: int) -> dict[str, float]:
    """Run in a fresh process: predict with std on ``n_points`` points inside the box of
    a field of ``n_voxels`` voxels; wall time and the growth of the process's peak RSS
    during the call (ru_maxrss: the dual-tree search's pair lists are C++ vectors that
    tracemalloc does not see)."""
    rng = np.random.default_rng(7)
    data = sample_passes(SyntheticFanConfig(), np.random.default_rng(3))
    field = VoxelKernelField().fit(data.centers_m, data.X_m, data.d)
    field = field.transfer(rng.uniform(-1.0, 1.0, (n_voxels, 3)))
    X = rng.uniform(-1.0, 1.0, (n_points, 3))
    base_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    field.predict(X, return_std=True)
    seconds = time.perf_counter() - t0
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"s": seconds, "mb": (peak_kb - base_kb) / 1024}


def bench_predict_big(n_voxels: int = 50_000, n_points: int = 10_000) -> dict[str, float]:
    """One timed call (it is long) of :func:`_big_predict` in a spawned process."""
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=spawn) as pool:
        out = pool.submit(_big_predict, n_voxels, n_points).result()
    return {
        "predict_10k_x_50k_voxels_s": out["s"],
        "predict_10k_x_50k_voxels_peak_mb": out["mb"],
    }


def bench_vs_gp(seeds: range, repeats: int = 5) -> dict[str, float]:
    """Few-shot accuracy and fit time vs an anisotropic GP on the same samples.

    The GP gets the same 40 samples but not the voxels (it has no semantic prior);
    it is timed with scikit-learn's default single optimizer start and with 4
    restarts. Each fit time is the median of ``repeats`` warm fits."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    cfg = SyntheticFanConfig(intensity=0.06, noise_std=0.02)
    rows = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        data = sample_passes(cfg, rng)
        X_test = rng.uniform([0.2, -2.5, 1.0], [1.5, 2.5, 2.2], size=(1000, 3))
        y_test = truth_mean(cfg, X_test)
        centers = fan_voxel_centers(cfg)
        field = VoxelKernelField()
        t_field = median_time_s(
            lambda f=field, c=centers, X=data.X_m, d=data.d: f.fit(c, X, d), repeats
        )
        row = [t_field, np.sqrt(np.mean((field.predict(X_test) - y_test) ** 2))]
        for restarts in (0, 4):
            kernel = ConstantKernel(0.1) * RBF(length_scale=[1.0, 1.0, 1.0]) + WhiteKernel(1e-3)
            gp = GaussianProcessRegressor(
                kernel, normalize_y=True, n_restarts_optimizer=restarts, random_state=seed
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # ConvergenceWarning at bounds is expected
                t_gp = median_time_s(lambda g=gp, X=data.X_m, d=data.d: g.fit(X, d), repeats)
            row += [t_gp, np.sqrt(np.mean((gp.predict(X_test) - y_test) ** 2))]
        rows.append(row)
    t_field, rmse_field, t_gp, rmse_gp, t_gp4, rmse_gp4 = np.median(np.array(rows), axis=0)
    return {
        "fewshot_field_fit_ms": t_field * 1e3,
        "fewshot_gp_fit_ms": t_gp * 1e3,
        "fewshot_gp_4restarts_fit_ms": t_gp4 * 1e3,
        "fit_time_ratio_field_over_gp": t_field / t_gp,
        "fit_time_ratio_field_over_gp_4restarts": t_field / t_gp4,
        "fewshot_field_rmse": rmse_field,
        "fewshot_gp_rmse": rmse_gp,
        "fewshot_gp_4restarts_rmse": rmse_gp4,
        "rmse_ratio_field_over_gp": rmse_field / rmse_gp,
        "rmse_ratio_field_over_gp_4restarts": rmse_field / rmse_gp4,
    }


TARGETS = {
    "fit_N500_V200_ms": 50.0,
    "predict_10k_x_10fields_warehouse_ms": 20.0,
    "partial_fit_per_sample_us": 50.0,
    "predict_10k_x_50k_voxels_peak_mb": 1024.0,
    "fit_time_ratio_field_over_gp": 0.1,
    "fit_time_ratio_field_over_gp_4restarts": 0.1,
    "rmse_ratio_field_over_gp": 1.0,
    "rmse_ratio_field_over_gp_4restarts": 1.0,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--skip-big", action="store_true", help="skip the 50 k voxels x 10 k points case"
    )
    args = parser.parse_args()
    results: dict[str, float] = {}
    results |= bench_fit(args.repeats)
    results |= bench_predict(args.repeats)
    results |= bench_partial_fit(max(3, args.repeats // 3))
    results |= bench_vs_gp(range(1, 11))
    if not args.skip_big:
        results |= bench_predict_big()
    if args.json:
        print(json.dumps(results, indent=2))
        return
    table = Table(title="dfm2.disturbance benchmark (medians)")
    for col in ("measure", "value", "target"):
        table.add_column(col, justify="left" if col == "measure" else "right")
    for key, value in results.items():
        target = TARGETS.get(key)
        mark = "" if target is None else (" ok" if value <= target else " MISSED")
        table.add_row(key, f"{value:.4g}", "" if target is None else f"<= {target:g}{mark}")
    Console().print(table)


if __name__ == "__main__":
    main()
