"""Speed of ``dfm2 replay`` (issue 18): the experience pipeline over a recorded mission.

Records the two-fan demo mission as a ROS 2 bag (``dfm2 demo --record``, 240 x 180,
realistic perception; or takes ``--bag``), then, in one process with the MiniLM text
model loaded and one replay run to warm up: reads the bag into a MissionLog and
replays it with the offline reasoner ``--repeats`` times (fresh agent and library
each time). Prints the medians of the read and replay times, wall clock and CPU
(``time.process_time``: the one core's own seconds, which a machine shared with
other work does not inflate as it does the wall clock), the real-time factors (log
duration / time) of the replay and of read + replay, and the agent's per-call stage
times (wall clock, as the agent reports them) of the last replay.

``--baseline-src DIR`` measures another checkout's code too (``DIR`` is its ``src``,
e.g. the main branch's worktree): each side in its own process, alternating
``--rounds`` times, on the same bag, and prints both and their ratio, and whether
their events agree.

Target: replay >= 20 x real time on one core.

Run:  .venv/bin/python benchmarks/bench_replay.py [--bag BAG] [--repeats 3] [--json]
      .venv/bin/python benchmarks/bench_replay.py --baseline-src ../main/src
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

TARGET_REAL_TIME = 20.0
TIMES = ("read_wall_s", "read_cpu_s", "replay_wall_s", "replay_cpu_s")


def record_demo(folder: Path) -> Path:
    """The demo mission recorded into ``folder``; the bag's path."""
    from dfm2.eval.warehouse.demo import run_mission_demo

    bag = folder / "demo_bag"
    run_mission_demo(out_dir=folder / "run", figures=False, record_path=bag)
    return bag


def _timed(fn, *args):  # type: ignore[no-untyped-def]
    w, c = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - w, time.process_time() - c


def measure(bag: Path, repeats: int) -> dict:
    """Read and replay ``bag`` ``repeats`` times after one warm-up replay: the times
    of each (wall, CPU [s]), the log's duration and the last replay's events."""
    from dfm2.agent import method_config
    from dfm2.eval.common.events import event_list
    from dfm2.eval.rosbag import read_mission_log
    from dfm2.eval.rosbag.replay import log_calibration, replay_log
    from dfm2.perception import minilm_text_embedder

    minilm_text_embedder().encode(["warm up"])
    log = read_mission_log(bag)
    replay_log(log, method_config("dfm2"), log_calibration(log))  # numba caches, text cache
    runs: dict[str, list[float]] = {k: [] for k in TIMES}
    result = None
    for _ in range(repeats):
        log, rw, rc = _timed(read_mission_log, bag)
        result, pw, pc = _timed(replay_log, log, method_config("dfm2"), log_calibration(log))
        for k, v in zip(TIMES, (rw, rc, pw, pc), strict=True):
            runs[k].append(v)
    assert result is not None
    return {
        "bag": str(bag),
        "code": str(Path(sys.modules["dfm2"].__file__ or "").parent),  # imported above
        "log_duration_s": float(log.t_s[-1] - log.t_s[0]),
        "frames": len(log.frames),
        "runs": runs,
        "events": event_list(result.summary),
        "timings": result.summary["timings"],
    }


def summarise(r: dict) -> dict:
    """Medians over the runs and the real-time factors of one measurement."""
    med = {k: float(np.median(v)) for k, v in r["runs"].items()}
    d = r["log_duration_s"]
    out = {
        **{k: v for k, v in r.items() if k != "runs"},
        **med,
        "repeats": len(r["runs"][TIMES[0]]),
    }
    for clock in ("wall", "cpu"):
        out[f"real_time_{clock}"] = d / med[f"replay_{clock}_s"]
        out[f"real_time_read_and_replay_{clock}"] = d / (
            med[f"read_{clock}_s"] + med[f"replay_{clock}_s"]
        )
    out["target_real_time_factor"] = TARGET_REAL_TIME
    out["pass_cpu"] = out["real_time_cpu"] >= TARGET_REAL_TIME
    return out


def measure_in_child(src: Path, bag: Path, repeats: int) -> dict:
    """:func:`measure` in a fresh process importing dfm2 from ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    cmd = [sys.executable, __file__, "--bag", str(bag), "--repeats", str(repeats), "--child"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"bench_replay: the run with {src} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout)


def compare(src_new: Path, src_old: Path, bag: Path, repeats: int, rounds: int) -> dict:
    """Both sides, alternating, ``rounds`` times; their pooled runs."""
    pooled: dict[str, dict] = {}
    for _ in range(rounds):
        for side, src in (("new", src_new), ("old", src_old)):
            r = measure_in_child(src, bag, repeats)
            if side in pooled:
                for k in TIMES:
                    pooled[side]["runs"][k] += r["runs"][k]
            else:
                pooled[side] = r
    new, old = summarise(pooled["new"]), summarise(pooled["old"])
    keys = (
        "onset_s",
        "offset_s",
        "peak_nu_m",
        "cause",
        "length_scale_xy_m",
        "length_scale_z_m",
        "A",
    )
    same = [{k: e[k] for k in keys} for e in new["events"]] == [
        {k: e[k] for k in keys} for e in old["events"]
    ]
    ratio = {k: old[k] / new[k] for k in TIMES}
    return {"new": new, "old": old, "old_over_new": ratio, "same_events": same}


def _row(t: Table, name: str, r: dict) -> None:
    cells = [r["read_wall_s"], r["read_cpu_s"], r["replay_wall_s"], r["replay_cpu_s"]]
    cells += [r["real_time_wall"], r["real_time_cpu"], r["real_time_read_and_replay_cpu"]]
    t.add_row(name, str(r["repeats"]), *(f"{v:.3f}" for v in cells))


def report(results: dict[str, dict], ratio: dict | None, same: bool | None) -> None:
    first = next(iter(results.values()))
    title = (
        f"dfm2 replay of {first['frames']} frames, {first['log_duration_s']:.2f} s of log "
        "(offline reasoner, one thread; medians)"
    )
    t = Table(title=title)
    for col in ("code", "runs", "read wall [s]", "read CPU [s]", "replay wall [s]"):
        t.add_column(col, justify="right")
    for col in ("replay CPU [s]", "x real time (wall)", "x real time (CPU)", "read+replay x (CPU)"):
        t.add_column(col, justify="right")
    for name, r in results.items():
        _row(t, name, r)
    console = Console()
    console.print(t)
    if ratio is not None:
        console.print("old / new: " + ", ".join(f"{k} {v:.2f}x" for k, v in ratio.items()))
        console.print(f"same events (onset, offset, peak, cause, fit): {same}")
    r = results.get("new", first)
    fast = r["timings"].get("fast_loop", {})
    per = ", ".join(f"{k} {v['mean_ms']:.2f} ms" for k, v in fast.items() if "mean_ms" in v)
    slow = r["timings"].get("slow_loop_ms_per_event")
    console.print(f"per call (mean, wall): {per}; slow loop {slow} ms per event")
    verdict = "PASS" if r["pass_cpu"] else "FAIL"
    console.print(
        f"target >= {TARGET_REAL_TIME:.0f} x real time on one core (CPU): "
        f"{r['real_time_cpu']:.1f} -> {verdict}; machine load {os.getloadavg()[0]:.1f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bag", type=Path, default=None, help="a bag (default: record the demo)")
    ap.add_argument("--repeats", type=int, default=3, help="replays per process")
    ap.add_argument("--baseline-src", type=Path, default=None, help="another checkout's src")
    ap.add_argument("--rounds", type=int, default=2, help="alternations with --baseline-src")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure(args.bag, args.repeats)))
        return
    with tempfile.TemporaryDirectory() as tmp:
        bag = args.bag or record_demo(Path(tmp))
        if args.baseline_src is None:
            out: dict = {"new": summarise(measure(bag, args.repeats))}
            results, ratio, same = out, None, None
        else:
            import dfm2

            here = Path(dfm2.__file__).parents[1]  # the src this process imports
            out = compare(here, args.baseline_src.resolve(), bag, args.repeats, args.rounds)
            results = {"new": out["new"], "old": out["old"]}
            ratio, same = out["old_over_new"], out["same_events"]
    if args.json:
        print(json.dumps(out, indent=2))
        return
    report(results, ratio, same)


if __name__ == "__main__":
    main()
