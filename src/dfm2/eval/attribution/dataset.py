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
    DIR/flights/<id>/queries.json    flight info, per-period views (qNN.png / .npz)
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from itertools import zip_longest
from pathlib import Path
from typing import Any

import numpy as np

from dfm2._checks import check_positive
from dfm2.eval.attribution.wheeled import add_wheeled_events
from dfm2.eval.warehouse.flight import calibration_flight, fly_path
from dfm2.monitor.buffer import Frame
from dfm2.monitor.events import AdversityEvent
from dfm2.reasoning.base import Experience
from dfm2.reasoning.experience import (
    build_experience,
    candidates_from_frames,
    read_experience,
    write_experience,
)
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.drone.scenario import AisleSpec, HazardSpec, Scenario
from dfm2.sim.drone.warehouse import generate
from dfm2.sim.drone.wind import HazardWindField
from dfm2.sim.drone.world import DroneWorld
from dfm2.types import Observation, VelocityCommand

DATASET_SCHEMA_VERSION = 1
KIND = "tracking_error"  # the signal the quadrotor monitors
Progress = Callable[[str], None]


def _is_count(v: object) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool) and v >= 1


@dataclass(frozen=True)
class AttributionDatasetConfig:
    """How the dataset is made (see module docstring); lengths [m], times [s]."""

    n_events_min: int = 40
    cluttered_seeds: tuple[int, ...] = tuple(range(1, 31))
    sparse_seeds: tuple[int, ...] = tuple(range(101, 131))
    max_flights: int = 60
    min_wind_mps: float = 1.0
    aisles_per_scene: int = 4
    sparse_keep_fraction: float = 0.1
    aisle_clutter_margin_m: float = 1.5
    cruise_altitude_m: float = 1.5
    max_speed_mps: float = 3.0
    entry_offset_m: float = 2.0
    calibration_s: float = 8.0
    anticipative_period_s: float = 4.0
    min_visible_pixels: int = 20
    ignore_labels: tuple[str, ...] = ("floor", "wall")
    robot: str = "quadrotor"
    wheeled_seeds: tuple[int, ...] = (1, 2, 3, 4)  # corridor runs: attribution_wheeled

    def __post_init__(self) -> None:
        for key in ("cluttered_seeds", "sparse_seeds", "ignore_labels", "wheeled_seeds"):
            object.__setattr__(self, key, tuple(getattr(self, key)))
        for key in ("n_events_min", "max_flights", "aisles_per_scene", "min_visible_pixels"):
            if not _is_count(getattr(self, key)):
                raise ValueError(f"{key}: must be an integer >= 1, got {getattr(self, key)!r}")
        seeds = self.cluttered_seeds + self.sparse_seeds
        if not seeds or not all(_is_count(v) for v in seeds):
            raise ValueError(f"cluttered_seeds / sparse_seeds: need integers >= 1, got {seeds}")
        for key in ("min_wind_mps", "aisle_clutter_margin_m", "entry_offset_m"):
            check_positive(getattr(self, key), key, allow_zero=True)
        for key in ("cruise_altitude_m", "max_speed_mps", "calibration_s", "anticipative_period_s"):
            check_positive(getattr(self, key), key)
        if not 0.0 <= self.sparse_keep_fraction <= 1.0:
            raise ValueError(
                f"sparse_keep_fraction: must be in [0, 1], got {self.sparse_keep_fraction}"
            )

    def scenes(self) -> list[tuple[str, int]]:
        """(kind, seed) in build order: cluttered and sparse scenes alternate."""
        c = [("cluttered", s) for s in self.cluttered_seeds]
        s = [("sparse", v) for v in self.sparse_seeds]
        return [x for pair in zip_longest(c, s) for x in pair if x is not None]


@dataclass(frozen=True)
class GroundTruth:
    """truth.json of one event; ``true_label`` is None for an unexplained event."""

    true_label: str | None
    true_position_m: tuple[float, float, float] | None
    hazard_kind: str | None
    scene: str
    seed: int
    wind_mps: float
    flight_id: str = ""
    onset_s: float = 0.0
    offset_s: float = 0.0
    runner_up_label: str | None = None
    runner_up_wind_mps: float = 0.0


@dataclass(frozen=True)
class DatasetEvent:
    """One event: its experience and the ground truth."""

    event_id: str
    experience: Experience
    truth: GroundTruth

    @property
    def attributable(self) -> bool:
        """Whether a hazard explains the event (truth.true_label is set)."""
        return self.truth.true_label is not None


@dataclass(frozen=True)
class AnticipativeQuery:
    """One periodic view of a flight: time [s], frame and the labels visible in it."""

    t_s: float
    visible_labels: tuple[str, ...]
    frame: Frame


@dataclass(frozen=True)
class FlightInfo:
    """One flight: where it flew, how it ended, its events and (loaded) its views."""

    flight_id: str
    scene: str
    seed: int
    aisle: str
    outcome: str
    duration_s: float
    threshold_m: float
    event_ids: tuple[str, ...]
    queries: tuple[AnticipativeQuery, ...] = ()


@dataclass(frozen=True)
class DatasetIndex:
    """What :func:`build_dataset` wrote (index.json)."""

    directory: Path
    config: dict[str, Any]
    scenes: tuple[dict[str, Any], ...]  # scene, seed, aisles (1-based), threshold_m
    flight_ids: tuple[str, ...]
    event_ids: tuple[str, ...]
    counts: dict[str, Any]


@dataclass(frozen=True)
class Dataset:
    """A loaded dataset: index, events (experience + truth) and flights."""

    index: DatasetIndex
    events: tuple[DatasetEvent, ...]
    flights: tuple[FlightInfo, ...] = ()

    @property
    def attributable_events(self) -> tuple[DatasetEvent, ...]:
        """The events a hazard explains (the ones the metrics are computed on)."""
        return tuple(e for e in self.events if e.attributable)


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


def visible_labels(
    frame: Frame, label_names: dict[int, str], cfg: AttributionDatasetConfig
) -> list[str]:
    """Distinct labels with >= min_visible_pixels pixels in ``frame``, sorted."""
    ids, n = np.unique(frame.labels if frame.labels is not None else [], return_counts=True)
    names = {label_names.get(int(i), "") for i in ids[n >= cfg.min_visible_pixels]}
    return sorted(v for v in names if v and v not in cfg.ignore_labels)


class _QueryRecorder:
    """Forwards to a DroneWorld and keeps the first frame of every period [s]."""

    def __init__(self, world: DroneWorld, period_s: float) -> None:
        self._world, self._period = world, period_s
        self.frames: list[Frame] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)

    def _keep(self, obs: Observation) -> Observation:
        if obs.frame is not None and obs.t_s + 1e-9 >= len(self.frames) * self._period:
            self.frames.append(obs.frame)
        return obs

    def reset(self, scenario: Scenario, seed: int) -> Observation:
        self.frames = []
        return self._keep(self._world.reset(scenario, seed=seed))

    def step(self, command: VelocityCommand) -> Observation:
        return self._keep(self._world.step(command))


def _write_json(path: Path, doc: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=2))
    tmp.replace(path)


def _write_flight(
    fdir: Path, info: FlightInfo, rec: _QueryRecorder, cfg: AttributionDatasetConfig
) -> None:
    """queries.json (+ one PNG and NPZ per periodic view) of one flight."""
    from PIL import Image

    fdir.mkdir(parents=True, exist_ok=True)
    queries = []
    for i, f in enumerate(rec.frames):
        Image.fromarray(np.asarray(f.rgb)).save(fdir / f"q{i:02d}.png")
        arrays = {"depth_m": f.depth_m, "K": f.K, "T_world_cam": f.T_world_cam}
        labels = np.zeros(0, np.int32) if f.labels is None else f.labels
        np.savez_compressed(fdir / f"q{i:02d}.npz", **arrays, labels=labels)
        seen = visible_labels(f, rec.label_names, cfg)
        queries.append({"t_s": float(f.t_s), "stem": f"q{i:02d}", "visible_labels": seen})
    _write_json(fdir / "queries.json", {**asdict(info), "queries": queries})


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
    recorder = _QueryRecorder(world, cfg.anticipative_period_s)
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
            for k, (ev, frames) in enumerate(zip(rec.events, rec.event_frames, strict=True)):
                eid = f"{fid}-e{k + 1}"
                where = {"scene": kind, "seed": seed, "flight_id": fid}
                truths[eid] = event_truth(ev, flown.hazards, world.obstacles, wind_min, **where)
                exp = build_experience(ev, KIND, frames, rec.label_names, event_id=eid, robot=robot)
                onset = exp.onset_position_m
                if onset is not None:  # candidates: the whole event window
                    heading = float(exp.facts.get("heading_rad", 0.0))
                    cands = candidates_from_frames(frames, rec.label_names, onset, heading)
                    exp = replace(exp, candidates=cands)
                write_experience(exp, root / "events" / eid)
                _write_json(root / "events" / eid / "truth.json", asdict(truths[eid]))
                ids.append(eid)
            aisle, dur = scene.world.aisles[a].name, float(rec.t_s[-1])
            info = FlightInfo(fid, kind, seed, aisle, rec.outcome, dur, cal.threshold, tuple(ids))
            flights.append(info)
            _write_flight(root / "flights" / fid, info, recorder, cfg)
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
    _write_json(root / "index.json", {**doc, "counts": counts})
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


def _load_query(fdir: Path, q: dict[str, Any]) -> AnticipativeQuery:
    from PIL import Image

    rgb = np.asarray(Image.open(fdir / f"{q['stem']}.png").convert("RGB"))
    with np.load(fdir / f"{q['stem']}.npz", allow_pickle=False) as arr:
        labels = arr["labels"] if arr["labels"].ndim == 2 else None
        frame = Frame(float(q["t_s"]), rgb, arr["depth_m"], arr["K"], arr["T_world_cam"], labels)
    return AnticipativeQuery(float(q["t_s"]), tuple(q["visible_labels"]), frame)


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{what}: {path} not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{what}: {path} is not valid JSON ({exc})") from None


def load_dataset(directory: str | Path) -> Dataset:
    """Read a dataset written by :func:`build_dataset`; errors name the file."""
    root = Path(directory)
    if not root.is_dir():
        raise FileNotFoundError(f"dataset: {root} is not a directory")
    doc = _read_json(root / "index.json", "dataset index")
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
            t = _read_json(root / "events" / eid / "truth.json", "event truth")
            pos = t.get("true_position_m")
            truth = GroundTruth(**{**t, "true_position_m": None if pos is None else tuple(pos)})
            events.append(DatasetEvent(eid, read_experience(root / "events" / eid), truth))
        flights = []
        for fid in index.flight_ids:
            fdir = root / "flights" / fid
            f = _read_json(fdir / "queries.json", "flight queries")
            queries = tuple(_load_query(fdir, q) for q in f["queries"])
            flights.append(
                FlightInfo(**{**f, "event_ids": tuple(f["event_ids"]), "queries": queries})
            )
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"dataset: {root} is malformed ({type(exc).__name__}: {exc})") from None
    except OSError as exc:
        raise ValueError(f"dataset: {root} has an unreadable file ({exc})") from None
    return Dataset(index, tuple(events), tuple(flights))
