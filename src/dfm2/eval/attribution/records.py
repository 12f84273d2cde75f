"""What the attribution dataset is made of and how it is stored: its config, the
records (ground truth, events, flights, index) and their JSON / PNG / NPZ files.
Shared by the drone flights (:mod:`dfm2.eval.attribution.dataset`) and the wheeled
robot's drives (:mod:`dfm2.eval.attribution.wheeled`)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from itertools import zip_longest
from pathlib import Path
from typing import Any

import numpy as np

from dfm2._checks import check_positive
from dfm2._files import write_text_atomic
from dfm2._parse import loads_json
from dfm2.eval.common.perception import check_perception
from dfm2.monitor.buffer import Frame
from dfm2.perception.objects import ObjectDetector
from dfm2.reasoning.base import Experience
from dfm2.reasoning.experience import write_experience
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.splits import check_split, first_seed, split_of_seed
from dfm2.sim.core.truth import SceneTruth
from dfm2.sim.perception import SimulatedPerception, perception_preset
from dfm2.types import Observation, VelocityCommand

DATASET_SCHEMA_VERSION = 3  # 2: truth boxes and scene truth; 3: splits, candidates' looks
SCENE_TRUTH_FILE = "scene_truth.npz"  # the simulator's truth of an event's / flight's frames
Box = tuple[tuple[float, float, float], tuple[float, float, float], float]


def _is_count(v: object) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool) and v >= 1


# the tune split's seeds of each scene list; the test split's are these + 100 000
DEFAULT_SEEDS = {
    "cluttered_seeds": range(1, 31),
    "sparse_seeds": range(101, 131),
    "wheeled_seeds": range(1, 5),
}


@dataclass(frozen=True)
class AttributionDatasetConfig:
    """How the dataset is made (see module docstring); lengths [m], times [s].

    split: the worlds' split (``"test"`` for reported results, ``"tune"`` for
    development; :mod:`dfm2.sim.core.splits`); cluttered_seeds, sparse_seeds,
    wheeled_seeds: None for the split's (tune: 1–30, 101–130, 1–4; test: the same
    plus 100 000), or explicit seeds, all in the split.
    """

    n_events_min: int = 40
    split: str = "test"
    cluttered_seeds: tuple[int, ...] | None = None  # None: the split's (see scenes)
    sparse_seeds: tuple[int, ...] | None = None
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
    wheeled_seeds: tuple[int, ...] | None = None  # corridor runs: attribution_wheeled
    perception: str = "realistic"  # the simulated perception preset (candidates, views)

    def __post_init__(self) -> None:
        check_perception(self.perception)
        offset = first_seed(check_split(self.split)) - 1  # tune 0, test 100 000
        for key, default in DEFAULT_SEEDS.items():
            seeds = getattr(self, key)
            seeds = tuple(default) if seeds is None else tuple(seeds)
            if getattr(self, key) is None:
                seeds = tuple(offset + v for v in seeds)
            elif not all(_is_count(v) and split_of_seed(v) == self.split for v in seeds):
                raise ValueError(
                    f"{key}: every seed must lie in the {self.split} split, got {seeds}"
                )
            object.__setattr__(self, key, seeds)
        object.__setattr__(self, "ignore_labels", tuple(self.ignore_labels))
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
    """truth.json of one event; ``true_label`` is None for an unexplained event.
    true_boxes_m: the cause's body as (centre, size, yaw) boxes [m, rad], what a named
    cause's localised voxels are scored against."""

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
    true_boxes_m: tuple[Box, ...] = ()

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> GroundTruth:
        """The record :func:`dataclasses.asdict` wrote (lists back to tuples)."""
        pos = doc.get("true_position_m")
        boxes = tuple((tuple(c), tuple(s), float(y)) for c, s, y in doc.get("true_boxes_m", ()))
        return cls(
            **{**doc, "true_position_m": None if pos is None else tuple(pos), "true_boxes_m": boxes}
        )

    def box_set(self) -> BoxSet:
        """The true boxes as a :class:`~dfm2.sim.core.geometry.BoxSet`."""
        return BoxSet.from_boxes(list(self.true_boxes_m))


@dataclass(frozen=True)
class DatasetEvent:
    """One event: its experience, the ground truth, the frames cause localisation
    looks at (``views``, the agent's choice from the event window) and the
    simulator's truth of its keyframes and views (what the location scoring
    re-perceives them with)."""

    event_id: str
    experience: Experience
    truth: GroundTruth
    scene_truth: SceneTruth | None = None
    views: tuple[Frame, ...] = ()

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
    """One flight: where it flew, how it ended, its events and (loaded) its views with
    the simulator's truth of them."""

    flight_id: str
    scene: str
    seed: int
    aisle: str
    outcome: str
    duration_s: float
    threshold_m: float
    event_ids: tuple[str, ...]
    queries: tuple[AnticipativeQuery, ...] = ()
    scene_truth: SceneTruth | None = None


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


def true_object_boxes(
    truth: SceneTruth, label: str | None, position_m: Sequence[float] | None, reach_m: float = 0.5
) -> tuple[Box, ...]:
    """The boxes of the object labelled ``label`` at ``position_m`` [m]: every box of
    that label within ``reach_m`` of the position (a fan's hub sits in its housing, a
    torch's lens at its body's end); () for an unexplained event."""
    if label is None or position_m is None or not len(truth.boxes):
        return ()
    ids = np.array([i + 2 for i in range(len(truth.boxes))])
    named = np.array([truth.label_names.get(int(i)) == label for i in ids])
    near = truth.boxes.signed_distance(np.asarray(position_m, dtype=float))[0] <= reach_m
    pick = np.flatnonzero(named & near)
    b = truth.boxes
    return tuple(
        (
            tuple(float(v) for v in b.centers_m[i]),
            tuple(float(v) for v in b.sizes_m[i]),
            float(b.yaws_rad[i]),
        )
        for i in pick
    )


def with_true_boxes(gt: GroundTruth, truth: SceneTruth) -> GroundTruth:
    """``gt`` with the boxes of its cause (:func:`true_object_boxes`) filled in."""
    boxes = true_object_boxes(truth, gt.true_label, gt.true_position_m)
    if gt.true_label is not None and not boxes:
        raise ValueError(
            f"truth: no box labelled {gt.true_label!r} within 0.5 m of {gt.true_position_m}"
        )
    return replace(gt, true_boxes_m=boxes)


def visible_labels(
    frame: Frame, detector: ObjectDetector, cfg: AttributionDatasetConfig
) -> list[str]:
    """Distinct names of the objects ``detector`` finds in ``frame`` with at least
    min_visible_pixels pixels (ignore_labels left out), sorted."""
    names = {d.name for d in detector.detect(frame) if int(d.mask.sum()) >= cfg.min_visible_pixels}
    return sorted(v for v in names if v and v not in cfg.ignore_labels)


def dataset_perception(cfg: AttributionDatasetConfig) -> SimulatedPerception:
    """The simulated perception model the dataset's candidates and views come from."""
    return SimulatedPerception(perception_preset(cfg.perception))


class QueryRecorder:
    """Forwards to a world (drone or ground) and keeps the first frame of every
    period [s], with the names ``perception`` finds in it (see :func:`visible_labels`)
    and, in ``truth``, the world's truth of it."""

    def __init__(
        self,
        world: Any,
        period_s: float,
        perception: SimulatedPerception,
        cfg: AttributionDatasetConfig,
    ) -> None:
        self._world, self._period = world, period_s
        self._perception, self._cfg = perception, cfg
        self.frames: list[Frame] = []
        self.names: list[list[str]] = []
        self.truth = SceneTruth()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._world, name)

    def _keep(self, obs: Observation) -> Observation:
        if obs.frame is not None and obs.t_s + 1e-9 >= len(self.frames) * self._period:
            world_truth = self._world.scene_truth
            self.frames.append(obs.frame)
            t = float(obs.frame.t_s)
            pose = world_truth.camera_pose_at(t)
            self.truth.record(
                t, world_truth.labels_at(t), obs.frame.T_world_cam if pose is None else pose
            )
            self._perception.bind(world_truth)
            self.names.append(visible_labels(obs.frame, self._perception, self._cfg))
        return obs

    def reset(self, scenario: Any, seed: int) -> Observation:
        self.frames, self.names = [], []
        obs = self._world.reset(scenario, seed=seed)
        world_truth = self._world.scene_truth
        self.truth = SceneTruth(world_truth.capacity_frames)
        self.truth.reset(world_truth.label_names, world_truth.boxes)
        return self._keep(obs)

    def step(self, command: VelocityCommand) -> Observation:
        return self._keep(self._world.step(command))


def write_json(path: Path, doc: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(doc, indent=2))


def save_frame(directory: Path, stem: str, frame: Frame) -> dict[str, Any]:
    """``stem``.png (RGB) and ``stem``.npz (depth, K, pose) of one frame in
    ``directory``; returns its index entry ``{"t_s", "stem"}``."""
    from PIL import Image

    directory.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.asarray(frame.rgb)).save(directory / f"{stem}.png")
    arrays = {"depth_m": frame.depth_m, "K": frame.K, "T_world_cam": frame.T_world_cam}
    np.savez_compressed(directory / f"{stem}.npz", **arrays)
    return {"t_s": float(frame.t_s), "stem": stem}


def load_frame(directory: Path, entry: dict[str, Any]) -> Frame:
    """The frame :func:`save_frame` wrote for ``entry``."""
    from PIL import Image

    rgb = np.asarray(Image.open(directory / f"{entry['stem']}.png").convert("RGB"))
    with np.load(directory / f"{entry['stem']}.npz", allow_pickle=False) as arr:
        return Frame(float(entry["t_s"]), rgb, arr["depth_m"], arr["K"], arr["T_world_cam"])


def write_event(
    edir: Path,
    experience: Experience,
    truth: GroundTruth,
    scene_truth: SceneTruth,
    views: Sequence[Frame] = (),
) -> None:
    """An event's experience and truth.json; its localisation ``views`` (views.json +
    PNG / NPZ under views/) and the scene truth of its keyframes and views."""
    write_experience(experience, edir)
    write_json(edir / "truth.json", asdict(truth))
    entries = [save_frame(edir / "views", f"v{i:02d}", f) for i, f in enumerate(views)]
    write_json(edir / "views.json", entries)
    times = sorted({*(k.frame.t_s for k in experience.keyframes), *(f.t_s for f in views)})
    scene_truth.snapshot(times).save(edir / SCENE_TRUTH_FILE)


def load_views(edir: Path) -> tuple[Frame, ...]:
    """The localisation views :func:`write_event` wrote (none if it wrote no list)."""
    path = edir / "views.json"
    if not path.exists():
        return ()
    return tuple(load_frame(edir / "views", e) for e in read_json(path, "event views"))


def write_flight(
    fdir: Path, info: FlightInfo, rec: QueryRecorder, cfg: AttributionDatasetConfig
) -> None:
    """queries.json (+ one PNG and NPZ per periodic view, and the scene truth of the
    views if ``rec`` has one) of one flight."""
    queries = []
    for i, (f, seen) in enumerate(zip(rec.frames, rec.names, strict=True)):
        queries.append({**save_frame(fdir, f"q{i:02d}", f), "visible_labels": seen})
    doc = {k: v for k, v in asdict(info).items() if k not in ("queries", "scene_truth")}
    write_json(fdir / "queries.json", {**doc, "queries": queries})
    truth = getattr(rec, "truth", None)
    if truth is not None:
        truth.save(fdir / SCENE_TRUTH_FILE)


def load_query(fdir: Path, q: dict[str, Any]) -> AnticipativeQuery:
    """One periodic view of a flight, as :func:`write_flight` wrote it."""
    return AnticipativeQuery(float(q["t_s"]), tuple(q["visible_labels"]), load_frame(fdir, q))


def read_json(path: Path, what: str) -> Any:
    try:
        return loads_json(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{what}: {path} not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{what}: {path} is not valid JSON ({exc})") from None
