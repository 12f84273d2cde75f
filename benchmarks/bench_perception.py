"""Speed of the fast-loop perception path (paper §IV-A) and of the semantic map at scale.

Per frame (the neural encoder is excluded: random L2-normalised features at patch
resolution, stride 8, D = 384 stand in for it):

  1. hotspot_search       features vs K = 8 library entries → masks, best entry
  2. backproject          depth + pose → world points of the hot pixels
  3. lookup               patch index + per-entry scores of each point
  4. integrate            SemanticVoxelMap.integrate (feature table + index)

at 360 x 480 and 180 x 240, with every hot pixel (pixel_stride 1) and every other
row/col (pixel_stride 2). ~10-20 % of pixels are hot (blobs of cells close to a
library entry); the camera moves 5 cm and yaws 0.5 deg per frame so the map grows.
Target: >= 100 Hz at 360 x 480 on one core (BLAS / OpenMP limited to one thread).

Map at scale: memory of a map holding 1 M voxels, the time to integrate one
frame's hot points into it (new voxels each time), the same into a full map
(max_voxels = 1 M, so eviction runs) and a text query over all voxels.
Occupancy: OccupancyMap.integrate_depth of the same 360 x 480 depth images
(pixel_stride 2 and 4) and nearest-obstacle distance for 10 k points.

Run:  .venv/bin/python benchmarks/bench_perception.py [--frames 100] [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from dfm2.mapping import OccupancyMap, SemanticVoxelMap, SemanticVoxelMapConfig  # noqa: E402
from dfm2.perception.backprojection import backproject, patch_index  # noqa: E402
from dfm2.perception.base import DenseFeatures  # noqa: E402
from dfm2.perception.hotspots import hotspot_search  # noqa: E402

D, K_ENTRIES, STRIDE, THRESHOLD = 384, 8, 8, 0.5
TARGET_HZ = 100.0


@dataclass(frozen=True)
class SyntheticFrame:
    features: DenseFeatures
    depth_m: np.ndarray
    K: np.ndarray


def _unit(x: np.ndarray) -> np.ndarray:
    return (x / np.linalg.norm(x, axis=-1, keepdims=True)).astype(np.float32)


def make_frames(shape: tuple[int, int], n: int, lib: np.ndarray, rng: np.random.Generator):
    """``n`` frames: a room-like depth image (floor ramp + boxes, 3 % missing) and
    features with 3-4 hot blobs covering ~15 % of the cells."""
    H, W = shape
    h, w = -(-H // STRIDE), -(-W // STRIDE)
    f = 0.5 * W / np.tan(np.deg2rad(35.0))  # 70 deg horizontal field of view
    K = np.array([[f, 0.0, (W - 1) / 2], [0.0, f, (H - 1) / 2], [0.0, 0.0, 1.0]])
    rows = np.arange(H)[:, None] / H
    frames = []
    for _ in range(n):
        depth = np.broadcast_to(8.0 - 5.0 * rows, (H, W)).astype(np.float32).copy()
        feats = _unit(rng.normal(size=(h, w, D)))
        covered = 0.0
        while covered < 0.15:
            bh, bw = rng.integers(h // 6, h // 3), rng.integers(w // 8, w // 4)
            r0, c0 = rng.integers(0, h - bh), rng.integers(0, w - bw)
            k = rng.integers(0, K_ENTRIES)
            noise = rng.normal(size=(bh, bw, D)) / np.sqrt(D)
            feats[r0 : r0 + bh, c0 : c0 + bw] = _unit(lib[k] + 0.8 * noise)
            depth[r0 * STRIDE : (r0 + bh) * STRIDE, c0 * STRIDE : (c0 + bw) * STRIDE] -= 1.0
            covered = float(np.mean((feats @ lib.T).max(axis=-1) >= THRESHOLD))
        depth[rng.random((H, W)) < 0.03] = np.nan
        frames.append(SyntheticFrame(DenseFeatures(feats, STRIDE, (H, W)), depth, K))
    return frames


def pose(i: int) -> np.ndarray:
    """Camera-to-world pose of frame ``i``: forward along the yawing heading."""
    yaw = np.deg2rad(0.5 * i)
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R_cam = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # RDF → ENU
    T = np.eye(4)
    T[:3, :3] = Rz @ R_cam
    T[:3, 3] = [0.05 * i * c, 0.05 * i * s, 1.2]
    return T


def hot_pixels(fr: SyntheticFrame, lib: np.ndarray, hot_res: str):
    """Hotspot search and the (H, W) hot mask.

    ``"full"``: masks upsampled by ``hotspot_search`` itself (``output_shape`` =
    image); ``"patch"``: search at patch resolution (``output_shape`` = (h, w)) and
    a ``np.repeat`` upsample of the any-entry mask (same cell rule for a tiled grid).
    """
    if hot_res == "full":
        res = hotspot_search(fr.features, lib, thresholds=THRESHOLD)
        return res, res.best_entry >= 0
    h, w = fr.features.features.shape[:2]
    H, W = fr.depth_m.shape
    res = hotspot_search(fr.features, lib, thresholds=THRESHOLD, output_shape=(h, w))
    on = res.best_entry >= 0
    return res, np.repeat(np.repeat(on, STRIDE, axis=0), STRIDE, axis=1)[:H, :W]


def run_pipeline(
    frames, lib, n_frames: int, pixel_stride: int, hot_res: str, dtype: str, warmup: int = 10
) -> dict:
    cfg = SemanticVoxelMapConfig(voxel_size_m=0.2, feature_dtype=dtype)
    vmap = SemanticVoxelMap(D, cfg, num_entries=K_ENTRIES)
    stages = ("hotspot", "backproject", "lookup", "integrate")
    times = {s: [] for s in stages}
    hot, points = [], []
    for i in range(warmup + n_frames):
        fr = frames[i % len(frames)]
        T = pose(i)
        t0 = time.perf_counter()
        res, mask = hot_pixels(fr, lib, hot_res)
        t1 = time.perf_counter()
        bp = backproject(fr.depth_m, fr.K, T, mask=mask, max_range_m=20.0,
                         pixel_stride=pixel_stride)  # fmt: skip
        t2 = time.perf_counter()
        idx = patch_index(fr.features, bp.pixel_rc)
        sim_cells = np.ascontiguousarray(res.similarity.reshape(K_ENTRIES, -1).T)  # (h·w, K)
        scores = sim_cells[idx]
        table = fr.features.features.reshape(-1, D)
        t3 = time.perf_counter()
        vmap.integrate(bp.points_world, table, entry_scores=scores, stamp=float(i),
                       feature_index=idx)  # fmt: skip
        t4 = time.perf_counter()
        if i >= warmup:
            for s, dt in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
                times[s].append(dt)
            hot.append(float(mask.mean()))
            points.append(len(bp))
    med = {f"{s}_ms": float(np.median(v)) * 1e3 for s, v in times.items()}
    total = np.sum([times[s] for s in stages], axis=0)
    med["total_ms"] = float(np.median(total)) * 1e3
    med["hz"] = 1e3 / med["total_ms"]
    med["hot_fraction"] = float(np.mean(hot))
    med["points_per_frame"] = float(np.mean(points))
    med["voxels_after"] = len(vmap)
    return med


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e3


def _grid_points(n_side: int, voxel: float, offset: np.ndarray) -> np.ndarray:
    ii = np.arange(n_side)
    g = np.stack(np.meshgrid(ii, ii, ii, indexing="ij"), -1).reshape(-1, 3)
    return offset + (g + 0.5) * voxel


def bench_large_map(frames, lib, repeats: int, rng: np.random.Generator, dtype: str) -> dict:
    """1 M voxels (a 100³ block) then frame-sized batches of new voxels."""
    voxel = 0.2
    table = _unit(rng.normal(size=(4096, D)))
    pts = _grid_points(100, voxel, np.zeros(3))
    fr = frames[0]
    res = hotspot_search(fr.features, lib, thresholds=THRESHOLD)
    bp = backproject(fr.depth_m, fr.K, pose(0), mask=res.best_entry >= 0)
    idx = patch_index(fr.features, bp.pixel_rc)
    scores = np.ascontiguousarray(res.similarity.reshape(K_ENTRIES, -1).T)[idx]
    frame_table = fr.features.features.reshape(-1, D)
    out: dict = {"frame_points": len(bp)}
    for label, max_voxels in (("1M", 2_000_000), ("1M_full", 1_000_000)):
        cfg = SemanticVoxelMapConfig(voxel_size_m=voxel, max_voxels=max_voxels, feature_dtype=dtype)
        vmap = SemanticVoxelMap(D, cfg, num_entries=K_ENTRIES)
        t0 = time.perf_counter()
        for chunk in np.array_split(np.arange(len(pts)), 10):
            vmap.integrate(pts[chunk], table, feature_index=chunk % len(table),
                           entry_scores=np.zeros((chunk.size, K_ENTRIES)), stamp=0.0)  # fmt: skip
        build_s = time.perf_counter() - t0
        shift = [np.array([100.0 + 10.0 * r, 0.0, 0.0]) for r in range(repeats + 1)]
        ms = []
        for r in range(repeats + 1):  # new voxels every call (shifted copies of the frame)
            t0 = time.perf_counter()
            vmap.integrate(bp.points_world + shift[r], frame_table, entry_scores=scores,
                           stamp=1.0 + r, feature_index=idx)  # fmt: skip
            ms.append((time.perf_counter() - t0) * 1e3)
        out[f"{label}_voxels"] = len(vmap)
        out[f"{label}_build_s"] = build_s
        out[f"{label}_first_integrate_ms"] = ms[0]
        out[f"{label}_integrate_ms"] = float(np.median(ms[1:]))
        out[f"{label}_max_integrate_ms"] = float(np.max(ms[1:]))
        if label == "1M":
            out["nbytes_MB"] = vmap.nbytes / 1e6
            out["bytes_per_voxel"] = vmap.bytes_per_voxel
            out["query_text_ms"] = median_ms(lambda m=vmap: m.query_text_embedding(lib[0], 0.5), 3)
        del vmap
    return out


def bench_occupancy(frames, n_frames: int, rng: np.random.Generator) -> dict:
    """OccupancyMap.integrate_depth per frame and nearest-obstacle queries (10 k points)."""
    out: dict = {}
    q = rng.uniform([0.0, -5.0, 0.0], [10.0, 5.0, 3.0], size=(10_000, 3))
    for stride in (2, 4):
        occ = OccupancyMap()
        ms, ms_query, ms_cached = [], [], []
        for i in range(n_frames):
            fr = frames[i % len(frames)]
            t0 = time.perf_counter()
            occ.integrate_depth(fr.depth_m, fr.K, pose(i), pixel_stride=stride)
            t1 = time.perf_counter()
            occ.distance_to_nearest(q)  # rebuilds the KD tree: the map changed
            t2 = time.perf_counter()
            occ.distance_to_nearest(q)
            t3 = time.perf_counter()
            ms.append(t1 - t0)
            ms_query.append(t2 - t1)
            ms_cached.append(t3 - t2)
        out[f"stride{stride}_integrate_ms"] = float(np.median(ms)) * 1e3
        out[f"stride{stride}_query_10k_rebuild_ms"] = float(np.median(ms_query)) * 1e3
        out[f"stride{stride}_query_10k_cached_ms"] = float(np.median(ms_cached)) * 1e3
        out[f"stride{stride}_voxels"] = len(occ)
        out[f"stride{stride}_occupied"] = len(occ.occupied_centers())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100, help="timed frames per configuration")
    ap.add_argument("--repeats", type=int, default=9, help="repeats of the 1 M-voxel integrate")
    ap.add_argument("--skip-large", action="store_true", help="skip the 1 M-voxel map")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--feature-dtype", default="float16", choices=("float16", "float32"))
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    lib = _unit(rng.normal(size=(K_ENTRIES, D)))
    results: dict = {"pipeline": {}, "threads": 1, "feature_dtype": args.feature_dtype}
    with threadpool_limits(limits=1):
        frames_by_shape = {s: make_frames(s, 8, lib, rng) for s in ((360, 480), (180, 240))}
        for shape, frames in frames_by_shape.items():
            for hot_res in ("full", "patch"):
                for stride in (1, 2):
                    key = f"{shape[0]}x{shape[1]}_{hot_res}_stride{stride}"
                    results["pipeline"][key] = run_pipeline(
                        frames, lib, args.frames, stride, hot_res, args.feature_dtype
                    )
        results["occupancy_360x480"] = bench_occupancy(frames_by_shape[(360, 480)], 30, rng)
        if not args.skip_large:
            results["large_map"] = bench_large_map(
                frames_by_shape[(360, 480)], lib, args.repeats, rng, args.feature_dtype
            )
    if args.json:
        print(json.dumps(results, indent=2))
        return
    console = Console(width=150)
    table = Table(title=f"perception fast loop, 1 thread, D={D}, K={K_ENTRIES}, stride {STRIDE}")
    cols = ("hotspot_ms", "backproject_ms", "lookup_ms", "integrate_ms", "total_ms", "hz",
            "hot_fraction", "points_per_frame", "voxels_after")  # fmt: skip
    table.add_column("config")
    for c in cols:
        table.add_column(c, justify="right")
    for key, r in results["pipeline"].items():
        ok = r["hz"] >= TARGET_HZ or not key.startswith("360x480")
        table.add_row(key, *[f"{r[c]:.3g}" if isinstance(r[c], float) else str(r[c]) for c in cols],
                      style=None if ok else "red")  # fmt: skip
    console.print(table)
    titles = {
        "occupancy_360x480": "occupancy map, 360 x 480 depth, 0.2 m voxels",
        "large_map": f"semantic map at 1 M voxels ({args.feature_dtype} features)",
    }
    for section, title in titles.items():
        if section in results:
            t = Table(title=title)
            t.add_column("metric")
            t.add_column("value", justify="right")
            for k, v in results[section].items():
                t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
            console.print(t)


if __name__ == "__main__":
    main()
