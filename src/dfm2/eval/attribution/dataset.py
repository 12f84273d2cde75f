"""The simulated cause-attribution dataset (paper §VI-A, Table II); docs/attribution.md.

Scenes alternate "cluttered" (the warehouse of :func:`~dfm2.sim.drone.warehouse.generate`)
and "sparse" (decoys plus a seeded ``sparse_keep_fraction`` of the other clutter).
Per scene: one hazard-free calibration flight, then straight centre-line passes
down ``aisles_per_scene`` seeded aisles, each built with only its own rack-face
clutter. Each detected event is an experience (candidates from every buffered frame
of the event window) with a ground truth: the hazard whose own mean wind over the breach
positions x_obs is strongest, if above ``min_wind_mps`` (else "unexplained"). Every
``anticipative_period_s`` the current view is kept for the anticipative mechanism::

    DIR/index.json                   resolved config, scenes, flights, events, counts
    DIR/events/<id>/experience.json  write_experience (+ keyframe PNG / NPZ), truth.json
    DIR/events/<id>/views.json       the frames cause localisation looks at (views/vNN.*)
    DIR/events/<id>/scene_truth.npz  the simulator's truth of keyframes and views (scoring)
    DIR/flights/<id>/queries.json    flight info, per-period views (qNN.png / .npz)
    DIR/flights/<id>/scene_truth.npz the simulator's truth of those views (scoring only)
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from dfm2.agent.stage_configs import SlowLoopConfig
from dfm2.agent.stages import localisation_views
from dfm2.eval.attribution.records import (
    DATASET_SCHEMA_VERSION,
    SCENE_TRUTH_FILE,
    AnticipativeQuery,
    AttributionDatasetConfig,
    Dataset,
    DatasetEvent,
    DatasetIndex,
    FlightInfo,
    GroundTruth,
    QueryRecorder,
    dataset_perception,
    load_query,
    load_views,
    read_json,
    visible_labels,
    with_true_boxes,
    write_event,
    write_flight,
    write_json,
)
from dfm2.eval.attribution.wheeled import add_wheeled_events
from dfm2.eval.warehouse.flight import calibration_flight, fly_path
from dfm2.monitor.events import AdversityEvent
from dfm2.reasoning.experience import build_experience, detected_candidates, read_experience
from dfm2.reasoning.signal_kinds import signal_kind
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.truth import SceneTruth
from dfm2.sim.drone.scenario import AisleSpec, HazardSpec, Scenario
from dfm2.sim.drone.warehouse import generate
from dfm2.sim.drone.wind import HazardWindField
from dfm2.sim.drone.world import DroneWorld

KIND = "tracking_error"  # the signal the quadrotor monitors
LOCALISATION_FRAMES = SlowLoopConfig().localisation_frames  # the agent's default
Progress = Callable[[str], None]


def scene_scenario(base: Scenario, kind: str, seed: int, keep_fraction: float) -> Scenario:
    """``base`` as a "cluttered" (unchanged) or "sparse" scene (decoys + a seeded
    ``keep_fraction`` of the other clutter)."""
    if kind == "cluttered":
        return base
    if kind != "sparse":
        raise ValueError(f"kind: expected 'cluttered' or 'sparse', got {kind!r}")
    keep = np.random.default_rng([seed, 7]).random(len(base.clutter)) < keep_fraction
    clutter = tuple(c for c, k in zip(base.clutter, keep, strict=True) if k or c.decoy)
    return replace(base, clutter=clutter)


def aisle_flight(
    scene: Scenario, aisle: AisleSpec, cfg: AttributionDatasetConfig
) -> tuple[Scenario, np.ndarray]:
    """The scene cropped to ``aisle`` (its rack-face clutter, every decoy and hazard)
    with start / goal at the ends of the straight centre-line pass (2, 3) [m]."""
    (x0, y), (x1, _) = aisle.start_m, aisle.end_m
    z = cfg.cruise_altitude_m
    path = np.array([[x0 - cfg.entry_offset_m, y, z], [x1 - 1.0, y, z]])
    reach = aisle.width_m / 2 + cfg.aisle_clutter_margin_m
    clutter = tuple(c for c in scene.clutter if c.decoy or abs(c.center_m[1] - y) <= reach)
    ends = {"start_m": tuple(path[0]), "goal_m": tuple(path[1]), "start_yaw_rad": 0.0}
    robot = replace(scene.robot, **ends, max_speed_mps=cfg.max_speed_mps)
    return replace(scene, clutter=clutter, robot=robot), path


def ground_truth_wind(
    hazards: Sequence[HazardSpec], obstacles: BoxSet, x_obs: np.ndarray
) -> np.ndarray:
    """(H,) mean wind speed [m/s] of each hazard alone (gusts off) over x_obs (M, 3)."""
    out = np.zeros(len(hazards))
    for i, h in enumerate(hazards):
        wind = HazardWindField([replace(h, gust_fraction=0.0)], obstacles=obstacles)
        out[i] = float(np.linalg.norm(wind(0.0, x_obs), axis=1).mean()) if len(x_obs) else 0.0
    return out


def event_truth(
    event: AdversityEvent,
    hazards: Sequence[HazardSpec],
    obstacles: BoxSet,
    min_wind_mps: float,
    **where: Any,
) -> GroundTruth:
    """The hazard of strongest mean wind over the breach positions, if > min_wind_mps
    (else an unexplained truth); ``where``: scene, seed, flight_id."""
    x = event.samples.x_obs if event.samples.x_obs is not None else np.zeros((0, 3))
    wind = ground_truth_wind(hazards, obstacles, x)
    order = np.argsort(-wind, kind="stable")
    best = hazards[order[0]] if len(order) and wind[order[0]] > min_wind_mps else None
    second = int(order[1]) if len(order) > 1 else None
    return GroundTruth(
        true_label=None if best is None else best.label,
        true_position_m=None if best is None else tuple(float(v) for v in best.position_m),
        hazard_kind=None if best is None else best.kind,
        wind_mps=float(wind[order[0]]) if len(order) else 0.0,
        onset_s=float(event.onset_s),
        offset_s=float(event.offset_s),
        runner_up_label=None if second is None else hazards[second].label,
        runner_up_wind_mps=0.0 if second is None else float(wind[second]),
        **where,
    )


def build_dataset(
    directory: str | Path,
    config: AttributionDatasetConfig | None = None,
    progress: Progress | None = None,
) -> DatasetIndex:
    """Fly scenes until ``n_events_min`` attributable events or ``max_flights``
    flights, writing everything under ``directory`` (index.json last)."""
    cfg = config or AttributionDatasetConfig()
    if not isinstance(cfg, AttributionDatasetConfig):
        raise ValueError(f"config: expected AttributionDatasetConfig, got {type(cfg).__name__}")
    root, say, t0 = Path(directory), progress or (lambda _msg: None), time.perf_counter()
    world = DroneWorld()
    perception = dataset_perception(cfg)
    cause_texts = perception.encode_text(list(signal_kind(KIND).mechanism_phrases))
    recorder = QueryRecorder(world, cfg.anticipative_period_s, perception, cfg)
    scenes: list[dict[str, Any]] = []
    flights: list[FlightInfo] = []
    truths: dict[str, GroundTruth] = {}
    failed: list[str] = []  # flights the simulator could not fly
    wind_min, robot = cfg.min_wind_mps, cfg.robot
    for kind, seed in cfg.scenes():
        n_ok = sum(t.true_label is not None for t in truths.values())
        if n_ok >= cfg.n_events_min or len(flights) + len(failed) >= cfg.max_flights:
            break
        scene = scene_scenario(generate(seed), kind, seed, cfg.sparse_keep_fraction)
        n = min(cfg.aisles_per_scene, len(scene.world.aisles))
        rng = np.random.default_rng([seed, 11])
        picks = sorted(rng.choice(len(scene.world.aisles), n, replace=False).tolist())
        first, path = aisle_flight(scene, scene.world.aisles[picks[0]], cfg)
        cal = calibration_flight(world, first, seed, path, duration_s=cfg.calibration_s)
        aisles = [i + 1 for i in picks]
        scenes.append({"scene": kind, "seed": seed, "aisles": aisles, "threshold_m": cal.threshold})
        for a in picks[: cfg.max_flights - len(flights) - len(failed)]:
            flown, path = aisle_flight(scene, scene.world.aisles[a], cfg)
            fid = f"{kind}-s{seed}-a{a + 1}"
            try:
                rec = fly_path(recorder, flown, seed, path, calibration=cal)  # type: ignore[arg-type]
            except (AssertionError, FloatingPointError) as exc:  # PyFlyt asserts on NaN motors
                failed.append(f"{fid}: {type(exc).__name__}: {exc}")
                say(f"{fid}: simulator failure, flight skipped ({exc})")
                continue
            ids = []
            views = zip(rec.events, rec.event_frames, rec.event_truth, strict=True)
            for k, (ev, frames, truth) in enumerate(views):
                eid = f"{fid}-e{k + 1}"
                where = {"scene": kind, "seed": seed, "flight_id": fid}
                gt = event_truth(ev, flown.hazards, world.obstacles, wind_min, **where)
                truths[eid] = with_true_boxes(gt, truth)
                perception.bind(truth)
                exp = build_experience(ev, KIND, frames, perception, event_id=eid, robot=robot)
                onset = exp.onset_position_m
                if onset is not None:  # candidates: the whole event window
                    heading = float(exp.facts.get("heading_rad", 0.0))
                    feats = [perception.encode_frame(f) for f in frames]
                    cands = detected_candidates(
                        frames, perception, onset, heading, feats, cause_texts=cause_texts
                    )
                    exp = replace(exp, candidates=cands)
                views = localisation_views(frames, ev.offset_s, LOCALISATION_FRAMES)
                write_event(root / "events" / eid, exp, truths[eid], truth, views)
                ids.append(eid)
            aisle, dur = scene.world.aisles[a].name, float(rec.t_s[-1])
            info = FlightInfo(fid, kind, seed, aisle, rec.outcome, dur, cal.threshold, tuple(ids))
            flights.append(info)
            write_flight(root / "flights" / fid, info, recorder, cfg)
            n_ok = sum(t.true_label is not None for t in truths.values())
            say(f"{fid}: {rec.outcome}, {len(ids)} event(s), {n_ok} attributable so far")
    world.close()
    add_wheeled_events(root, cfg, scenes, flights, truths, say)  # within max_flights
    counts = {
        **_counts(list(truths.values()), len(flights), cfg),
        "build_s": round(time.perf_counter() - t0, 1),
        "failed_flights": failed,
    }
    index = DatasetIndex(
        root, asdict(cfg), tuple(scenes), tuple(f.flight_id for f in flights), tuple(truths), counts
    )
    lists = {"scenes": scenes, "flights": list(index.flight_ids), "events": list(truths)}
    doc = {"schema_version": DATASET_SCHEMA_VERSION, "config": index.config, **lists}
    write_json(root / "index.json", {**doc, "counts": counts})
    return index


def _counts(truths: list[GroundTruth], n_flights: int, cfg: AttributionDatasetConfig) -> dict:
    ok = [t for t in truths if t.true_label is not None]
    by = {k: dict(Counter(str(getattr(t, k)) for t in ok)) for k in ("scene", "hazard_kind")}
    return {
        "flights": n_flights,
        "events": len(truths),
        "attributable": len(ok),
        "unexplained": len(truths) - len(ok),
        "complete": len(ok) >= cfg.n_events_min,
        "attributable_by_scene": by["scene"],
        "attributable_by_kind": by["hazard_kind"],
    }


def _scene_truth(path: Path) -> SceneTruth | None:
    """The scene truth file beside an event's or flight's frames (None if absent: a
    hand-made dataset can be scored by names only)."""
    return SceneTruth.load(path) if path.exists() else None


def load_dataset(directory: str | Path) -> Dataset:
    """Read a dataset written by :func:`build_dataset`; errors name the file."""
    root = Path(directory)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset: {root} is not a directory")
    doc = read_json(root / "index.json", "dataset index")
    if not isinstance(doc, dict) or doc.get("schema_version") != DATASET_SCHEMA_VERSION:
        version = doc.get("schema_version") if isinstance(doc, dict) else None
        raise ValueError(
            f"dataset index: {root / 'index.json'} has schema_version {version!r}, "
            f"expected {DATASET_SCHEMA_VERSION}"
        )
    try:
        lists = (tuple(doc[k]) for k in ("scenes", "flights", "events"))
        index = DatasetIndex(root, doc["config"], *lists, doc["counts"])
        events = []
        for eid in index.event_ids:
            edir = root / "events" / eid
            truth = GroundTruth.from_json(read_json(edir / "truth.json", "event truth"))
            exp = read_experience(edir)
            scene_truth = _scene_truth(edir / SCENE_TRUTH_FILE)
            events.append(DatasetEvent(eid, exp, truth, scene_truth, load_views(edir)))
        flights = []
        for fid in index.flight_ids:
            fdir = root / "flights" / fid
            f = read_json(fdir / "queries.json", "flight queries")
            queries = tuple(load_query(fdir, q) for q in f["queries"])
            scene_truth = _scene_truth(fdir / SCENE_TRUTH_FILE)
            info = {**f, "event_ids": tuple(f["event_ids"]), "queries": queries}
            flights.append(FlightInfo(**info, scene_truth=scene_truth))
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"dataset: {root} is malformed ({type(exc).__name__}: {exc})") from None
    except OSError as exc:
        raise ValueError(f"dataset: {root} has an unreadable file ({exc})") from None
    return Dataset(index, tuple(events), tuple(flights))


__all__ = [
    "AnticipativeQuery",
    "AttributionDatasetConfig",
    "Dataset",
    "DatasetEvent",
    "DatasetIndex",
    "FlightInfo",
    "GroundTruth",
    "build_dataset",
    "load_dataset",
    "visible_labels",
]
