"""Speed of ``dfm2 replay`` (issue 18): the experience pipeline over a recorded mission.

Records the two-fan demo mission as a ROS 2 bag (``dfm2 demo --record``, 240 x 180,
realistic perception; or takes ``--bag``), then, in one process with the MiniLM text
model already loaded: reads the bag into a MissionLog, and replays it with the
offline reasoner ``--repeats`` times (fresh agent and library each time). Prints the
median read time, replay time and real-time factor (log duration / replay time, one
core), and the agent's per-frame stage times of the last replay.
Target: replay >= 20 x real time.

Run:  .venv/bin/python benchmarks/bench_replay.py [--bag BAG] [--repeats 3] [--json]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

TARGET_REAL_TIME = 20.0


def record_demo(folder: Path) -> Path:
    """The demo mission recorded into ``folder``; the bag's path."""
    from dfm2.eval.warehouse.demo import run_mission_demo

    bag = folder / "demo_bag"
    run_mission_demo(out_dir=folder / "run", figures=False, record_path=bag)
    return bag


def measure(bag: Path, repeats: int) -> dict:
    from dfm2.agent import method_config
    from dfm2.eval.rosbag import read_mission_log
    from dfm2.eval.rosbag.replay import log_calibration, replay_log
    from dfm2.perception import minilm_text_embedder

    minilm_text_embedder().encode(["warm up"])
    reads, replays, result, log = [], [], None, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        log = read_mission_log(bag)
        t1 = time.perf_counter()
        result = replay_log(log, method_config("dfm2"), log_calibration(log))
        t2 = time.perf_counter()
        reads.append(t1 - t0)
        replays.append(t2 - t1)
    assert log is not None and result is not None
    duration = float(log.t_s[-1] - log.t_s[0])
    replay_s = float(np.median(replays))
    return {
        "bag": str(bag),
        "log_duration_s": duration,
        "frames": len(log.frames),
        "read_s": float(np.median(reads)),
        "replay_s": replay_s,
        "real_time_factor": duration / replay_s,
        "target_real_time_factor": TARGET_REAL_TIME,
        "pass": duration / replay_s >= TARGET_REAL_TIME,
        "events": len(result.summary["events"]),
        "timings": result.summary["timings"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--bag", type=Path, default=None, help="a bag to replay (default: record the demo)"
    )
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = args.bag or record_demo(Path(tmp))
        r = measure(bag, args.repeats)
    if args.json:
        print(json.dumps(r, indent=2))
        return
    t = Table(title="dfm2 replay of the demo bag (one core, offline reasoner)")
    for col in ("log [s]", "frames", "read [s]", "replay [s]", "x real time"):
        t.add_column(col, justify="right")
    cells = (r["log_duration_s"], r["frames"], r["read_s"], r["replay_s"], r["real_time_factor"])
    t.add_row(*(f"{v:.2f}" if isinstance(v, float) else str(v) for v in cells))
    console = Console()
    console.print(t)
    fast = r["timings"].get("fast_loop", {})
    per = ", ".join(f"{k} {v['mean_ms']:.1f} ms" for k, v in fast.items() if "mean_ms" in v)
    console.print(f"per call (mean): {per}")
    verdict = "PASS" if r["pass"] else "FAIL"
    console.print(
        f"target >= {TARGET_REAL_TIME:.0f} x real time: {r['real_time_factor']:.2f} -> {verdict}"
    )


if __name__ == "__main__":
    main()
