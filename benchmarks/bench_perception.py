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

Simulated perception model (``--only sim-model`` runs this section alone; needs the
``sim`` and ``models`` extras): N frames (``--sim-frames``, default 30) of a seed-1
warehouse flight up the mission aisle at 240 x 180, then encode_frame + detect of
each frame at the ``oracle``, ``realistic`` and ``harsh`` presets, interleaved in
one process (preset order rotated per frame), each repeat with an empty view cache
(the cost of a frame never perceived before; per-episode caches stay warm). Prints
the median ms per frame of each preset and realistic / oracle and harsh / oracle.
Target: realistic <= 1.10 x oracle.

Run:  .venv/bin/python benchmarks/bench_perception.py [--frames 100] [--json]
      [--only fast-loop|occupancy|large-map|sim-model]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402
from typing import TYPE_CHECKING  # noqa: E402

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from dfm2.mapping import OccupancyMap, SemanticVoxelMap, SemanticVoxelMapConfig  # noqa: E402
from dfm2.perception.backprojection import backproject, patch_index  # noqa: E402
from dfm2.perception.base import DenseFeatures  # noqa: E402
from dfm2.perception.hotspots import hotspot_search  # noqa: E402

if TYPE_CHECKING:
    from dfm2.monitor.buffer import Frame
    from dfm2.sim.core.truth import SceneTruth

D, K_ENTRIES, STRIDE, THRESHOLD = 384, 8, 8, 0.5
TARGET_HZ = 100.0
SIM_PRESETS = ("oracle", "realistic", "harsh")
SIM_TARGET_RATIO = 1.10  # realistic / oracle cost per frame
SECTIONS = ("fast-loop", "occupancy", "large-map", "sim-model")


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


def warehouse_flight_frames(n_frames: int, seed: int = 1) -> tuple[list[Frame], SceneTruth]:
    """``n_frames`` camera frames (240 x 180) of a flight up the seed-``seed``
    warehouse's mission aisle (fewer if the episode ends first), and the world's
    truth of them."""
    from dfm2.sim.drone.warehouse import generate
    from dfm2.sim.drone.world import DroneWorld
    from dfm2.types import VelocityCommand

    scenario = generate(seed)
    scenario = replace(scenario, camera=replace(scenario.camera, width_px=240, height_px=180))
    goal = np.asarray(scenario.robot.goal_m, dtype=float)
    aisle = min(scenario.world.aisles, key=lambda a: abs(a.start_m[1] - goal[1]))
    waypoints = [np.array([aisle.start_m[0], aisle.start_m[1], goal[2]]), goal]
    world = DroneWorld()
    obs = world.reset(scenario, seed=seed)
    frames = [obs.frame]
    for _ in range(50 * n_frames):
        if len(frames) >= n_frames or obs.done:
            break
        pos = obs.state.position_m
        if len(waypoints) > 1 and np.linalg.norm(waypoints[0][:2] - pos[:2]) < 0.5:
            waypoints.pop(0)
        delta = waypoints[0] - pos
        dist = float(np.linalg.norm(delta[:2]))
        v = delta[:2] / max(dist, 1e-6) * min(scenario.robot.max_speed_mps, dist)
        vz = float(np.clip(delta[2], -0.5, 0.5))
        obs = world.step(VelocityCommand(float(v[0]), float(v[1]), vz))
        if obs.frame is not None:
            frames.append(obs.frame)
    truth = world.scene_truth.snapshot([f.t_s for f in frames])
    world.close()
    return frames, truth


def _perceive(model, frame) -> None:  # type: ignore[no-untyped-def]
    """Features (read: the grid is computed when first read) and detections."""
    feats = model.encode_frame(frame)
    assert feats.features.ndim == 3
    model.detect(frame, feats)


def bench_sim_model(n_frames: int, repeats: int) -> dict:
    """Per-frame cost of the simulated perception model at each preset (module doc)."""
    from dfm2.perception import minilm_text_embedder
    from dfm2.sim.perception import SimulatedPerception, perception_preset

    frames, truth = warehouse_flight_frames(n_frames)
    embedder = minilm_text_embedder()
    models = {p: SimulatedPerception(perception_preset(p), embedder, truth) for p in SIM_PRESETS}
    for model in models.values():  # warm: text embeddings, per-episode caches
        for fr in frames:
            _perceive(model, fr)
    times: dict[str, list[float]] = {p: [] for p in SIM_PRESETS}
    for r in range(repeats):
        for model in models.values():
            model.forget_views()
        for j, fr in enumerate(frames):
            shift = (r + j) % len(SIM_PRESETS)  # rotate who goes first: load drift hits all
            for p in SIM_PRESETS[shift:] + SIM_PRESETS[:shift]:
                model = models[p]
                t0 = time.perf_counter()
                _perceive(model, fr)
                times[p].append(time.perf_counter() - t0)
    out: dict = {"frames": len(frames), "repeats": repeats,
                 "shape": list(frames[0].rgb.shape[:2])}  # fmt: skip
    for p in SIM_PRESETS:
        out[f"{p}_ms"] = float(np.median(times[p])) * 1e3
    for p in SIM_PRESETS[1:]:
        out[f"{p}_over_oracle"] = out[f"{p}_ms"] / out["oracle_ms"]
    out["target_realistic_over_oracle"] = SIM_TARGET_RATIO
    out["pass"] = bool(out["realistic_over_oracle"] <= SIM_TARGET_RATIO)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100, help="timed frames per configuration")
    ap.add_argument("--repeats", type=int, default=9, help="repeats of the 1 M-voxel integrate")
    ap.add_argument("--skip-large", action="store_true", help="skip the 1 M-voxel map")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ap.add_argument("--feature-dtype", default="float16", choices=("float16", "float32"))
    ap.add_argument("--only", choices=SECTIONS, help="run one section only")
    ap.add_argument("--sim-frames", type=int, default=30, help="frames of the sim-model flight")
    ap.add_argument("--sim-repeats", type=int, default=10, help="timed passes over them")
    args = ap.parse_args()
    run = set(SECTIONS) if args.only is None else {args.only}
    if args.skip_large:
        run.discard("large-map")
    rng = np.random.default_rng(0)
    lib = _unit(rng.normal(size=(K_ENTRIES, D)))
    results: dict = {"pipeline": {}} if "fast-loop" in run else {}
    results.update(threads=1, feature_dtype=args.feature_dtype)
    with threadpool_limits(limits=1):
        if run & {"fast-loop", "occupancy", "large-map"}:
            frames_by_shape = {s: make_frames(s, 8, lib, rng) for s in ((360, 480), (180, 240))}
        if "fast-loop" in run:
            for shape, frames in frames_by_shape.items():
                for hot_res in ("full", "patch"):
                    for stride in (1, 2):
                        key = f"{shape[0]}x{shape[1]}_{hot_res}_stride{stride}"
                        results["pipeline"][key] = run_pipeline(
                            frames, lib, args.frames, stride, hot_res, args.feature_dtype
                        )
        if "occupancy" in run:
            results["occupancy_360x480"] = bench_occupancy(frames_by_shape[(360, 480)], 30, rng)
        if "large-map" in run:
            results["large_map"] = bench_large_map(
                frames_by_shape[(360, 480)], lib, args.repeats, rng, args.feature_dtype
            )
        if "sim-model" in run:
            try:
                results["sim_model"] = bench_sim_model(args.sim_frames, args.sim_repeats)
            except (ImportError, OSError) as exc:  # no simulator, or no MiniLM weights
                results["sim_model"] = {"skipped": f"{type(exc).__name__}: {exc}"}
    if args.json:
        print(json.dumps(results, indent=2))
        return
    console = Console(width=150)
    if "pipeline" in results:
        print_pipeline(console, results["pipeline"])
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
    if "sim_model" in results:
        print_sim_model(console, results["sim_model"])


def print_pipeline(console: Console, pipeline: dict) -> None:
    """The fast-loop table (one row per resolution / hot-pixel mode / pixel stride)."""
    table = Table(title=f"perception fast loop, 1 thread, D={D}, K={K_ENTRIES}, stride {STRIDE}")
    cols = ("hotspot_ms", "backproject_ms", "lookup_ms", "integrate_ms", "total_ms", "hz",
            "hot_fraction", "points_per_frame", "voxels_after")  # fmt: skip
    table.add_column("config")
    for c in cols:
        table.add_column(c, justify="right")
    for key, r in pipeline.items():
        ok = r["hz"] >= TARGET_HZ or not key.startswith("360x480")
        table.add_row(key, *[f"{r[c]:.3g}" if isinstance(r[c], float) else str(r[c]) for c in cols],
                      style=None if ok else "red")  # fmt: skip
    console.print(table)


def print_sim_model(console: Console, r: dict) -> None:
    """The simulated perception model's cost per preset, and the target."""
    if "skipped" in r:
        console.print(f"simulated perception model: skipped ({r['skipped']})")
        return
    h, w = r["shape"]
    console.print(
        f"simulated perception model: encode_frame + detect per {w} x {h} warehouse frame, "
        f"median of {r['frames']} frames x {r['repeats']} repeats, presets interleaved"
    )
    table = Table(title="simulated perception model")
    for col in ("preset", "ms / frame", "x oracle"):
        table.add_column(col, justify="left" if col == "preset" else "right")
    for p in SIM_PRESETS:
        ratio = "1" if p == "oracle" else f"{r[f'{p}_over_oracle']:.3f}"
        table.add_row(p, f"{r[f'{p}_ms']:.2f}", ratio)
    console.print(table)
    verdict = "PASS" if r["pass"] else "FAIL"
    console.print(
        f"target realistic / oracle <= {r['target_realistic_over_oracle']:.2f}: "
        f"{r['realistic_over_oracle']:.3f} -> {verdict}",
        style=None if r["pass"] else "red",
    )


if __name__ == "__main__":
    main()
