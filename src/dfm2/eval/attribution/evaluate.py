"""Cause-attribution benchmark (paper §VI-A, Table II): post-hoc vs anticipative.

Post-hoc (DFM2): each attributable event's experience goes to a
:class:`~dfm2.reasoning.base.CauseReasoner`; its ranked causes are the answer.
Anticipative (LaC / FORTRESS style): every periodic view of a flight goes to a
:class:`~dfm2.reasoning.base.HazardLister`; an event's answer is the pre-emptive
library built up to the event's offset — the union of everything listed so far,
deduplicated, ordered by confidence.

An output is *correct* if the object it names is the true cause: with ``scoring =
"location"`` (the default) when its localised cause voxels lie on the true object's
box (:mod:`dfm2.eval.attribution.locate`; post-hoc outputs are localised on the
event frames the agent's slow loop would use, a listed hazard on the view that
listed it); with ``"name"`` when
it equals the true label after :func:`normalise_label` or has MiniLM cosine ≥
``match_similarity`` to it. Both are computed; the other one is reported as
``by_other``.

Over the N events: precision@1 = fraction whose first output is correct; output precision =
correct outputs / all outputs; MRR = mean of 1 / rank of the first correct output
(0 if none); O_p = outputs per query (post-hoc: per event; anticipative: per
periodic call), with ``outputs_per_event`` the mean answer length. A failed query
(an exception, ``ok=False``, a lister's ``last_error``) answers nothing and is
counted in ``failures``. docs/attribution.md has the details.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from dfm2._checks import check_positive
from dfm2.eval.attribution.dataset import Dataset, DatasetEvent, FlightInfo
from dfm2.eval.attribution.locate import CauseLocator, LocationScoring, on_object
from dfm2.eval.attribution.metrics import (
    LabelMatcher,
    RankingMetrics,
    normalise_label,
    ranking_metrics,
)
from dfm2.reasoning.base import CauseReasoner, HazardLister, ListedHazard

Progress = Callable[[str], None]


SCORINGS = ("location", "name")


@dataclass(frozen=True)
class AttributionEvalConfig:
    """scoring: "location" (where the named cause is) or "name" (what it is called);
    match_similarity: MiniLM cosine at or above which a name matches the true label;
    location: the location scoring's margin and voxel share."""

    scoring: str = "location"
    match_similarity: float = 0.8
    location: LocationScoring = field(default_factory=LocationScoring)

    def __post_init__(self) -> None:
        if self.scoring not in SCORINGS:
            raise ValueError(f"scoring: must be one of {SCORINGS}, got {self.scoring!r}")
        if check_positive(self.match_similarity, "match_similarity") > 1.0:
            raise ValueError(f"match_similarity: must be in (0, 1], got {self.match_similarity}")


def anticipative_answer(
    listings: Sequence[tuple[float, Sequence[ListedHazard]]], until_s: float
) -> tuple[ListedHazard, ...]:
    """The pre-emptive library at ``until_s`` [s]: every hazard listed by a query at
    t_s ≤ until_s, one per normalised description (its highest confidence), ordered
    by confidence (ties: first listed first)."""
    return tuple(h for h, _ in anticipative_sources(listings, until_s))


def anticipative_sources(
    listings: Sequence[tuple[float, Sequence[ListedHazard]]], until_s: float
) -> tuple[tuple[ListedHazard, float], ...]:
    """:func:`anticipative_answer` with, for each hazard, the t_s [s] of the query whose
    listing was kept (the view it is localised on)."""
    best: dict[str, tuple[ListedHazard, float]] = {}
    for t_s, hazards in listings:
        if t_s > until_s:
            continue
        for h in hazards:
            key = normalise_label(h.description)
            if key not in best or h.confidence > best[key][0].confidence:
                best[key] = (h, t_s)  # a replaced key keeps its first-listed position
    return tuple(sorted(best.values(), key=lambda ht: -ht[0].confidence))


@dataclass(frozen=True)
class EventResult:
    """One event's answers under both mechanisms: ``*_correct`` by the configured
    scoring, ``*_other`` by the other one."""

    event_id: str
    scene: str
    true_label: str
    post_hoc: tuple[str, ...]
    post_hoc_correct: tuple[bool, ...]
    anticipative: tuple[str, ...]
    anticipative_correct: tuple[bool, ...]
    post_hoc_error: str | None = None
    latency_s: float = 0.0
    post_hoc_other: tuple[bool, ...] = ()
    anticipative_other: tuple[bool, ...] = ()


@dataclass(frozen=True)
class AttributionResult:
    """Both mechanisms' metrics (by ``scoring``), failures, per-scene breakdown,
    per-event answers and both mechanisms' metrics by the other scoring."""

    reasoner: str
    lister: str
    post_hoc: RankingMetrics
    anticipative: RankingMetrics
    failures: dict[str, int]
    by_scene: dict[str, dict[str, RankingMetrics]]
    events: tuple[EventResult, ...]
    scoring: str = "location"
    by_other: dict[str, RankingMetrics] | None = None

    def by_scene_counts(self) -> dict[str, int]:
        """Scored events per scene kind."""
        return {s: b["post_hoc"].n_events for s, b in self.by_scene.items()}

    def to_json(self, *, details: bool = False) -> dict[str, Any]:
        """{"events": N, "post_hoc": {...}, "anticipative": {...}, ...}; ``details``
        adds every event's answers."""
        out: dict[str, Any] = {
            "events": self.post_hoc.n_events,
            "reasoner": self.reasoner,
            "lister": self.lister,
            "scoring": self.scoring,
        }
        for key in ("post_hoc", "anticipative"):
            out[key] = {**asdict(getattr(self, key)), "failures": self.failures[key]}
        out["failures"] = dict(self.failures)
        out["by_scene"] = {
            s: {k: asdict(m) for k, m in blocks.items()} for s, blocks in self.by_scene.items()
        }
        other = next(s for s in SCORINGS if s != self.scoring)
        if self.by_other is not None:
            out[f"by_{other}"] = {k: asdict(m) for k, m in self.by_other.items()}
        if details:
            out["per_event"] = [asdict(e) for e in self.events]
        return out


def _post_hoc(
    reasoner: CauseReasoner, event: DatasetEvent
) -> tuple[tuple[str, ...], str | None, float]:
    t0 = time.perf_counter()
    try:
        att = reasoner.infer(event.experience)
    except Exception as exc:  # a reasoner must not raise; if it does, the event just fails
        return (), f"{type(exc).__name__}: {exc}", time.perf_counter() - t0
    if not att.ok:
        return (), att.error or "reasoner failed", time.perf_counter() - t0
    return tuple(c.description for c in att.causes), None, time.perf_counter() - t0


def _listings(
    lister: HazardLister, dataset: Dataset, flight_ids: set[str], robot: str
) -> tuple[dict[str, list[tuple[float, tuple[ListedHazard, ...]]]], dict[str, int], int]:
    """Per flight the (t_s, hazards) of every periodic query; listed count per flight;
    number of failed queries."""
    out: dict[str, list[tuple[float, tuple[ListedHazard, ...]]]] = {}
    listed: dict[str, int] = {}
    failures = 0
    for flight in dataset.flights:
        if flight.flight_id not in flight_ids:
            continue
        out[flight.flight_id] = []
        for q in flight.queries:
            try:
                hazards = tuple(lister.list_hazards([q.frame], list(q.visible_labels), robot))
                failed = getattr(lister, "last_error", None) is not None
            except Exception:  # counted, never fatal
                hazards, failed = (), True
            failures += failed
            out[flight.flight_id].append((q.t_s, () if failed else hazards))
        listed[flight.flight_id] = sum(len(h) for _, h in out[flight.flight_id])
    return out, listed, failures


def dataset_locator(dataset: Dataset) -> CauseLocator:
    """A :class:`CauseLocator` with the perception preset the dataset was built with."""
    from dfm2.eval.attribution.records import AttributionDatasetConfig, dataset_perception

    preset = str(dataset.index.config.get("perception", "realistic"))
    return CauseLocator(dataset_perception(AttributionDatasetConfig(perception=preset)))


def _unlocatable(events: Sequence[DatasetEvent], flights: dict[str, FlightInfo]) -> str | None:
    """Why the events cannot be scored by location (None if they can)."""
    for ev in events:
        if ev.scene_truth is None or not ev.truth.true_boxes_m:
            return f"event {ev.event_id} has no scene truth or true box"
        flight = flights.get(ev.truth.flight_id)
        if flight is not None and flight.queries and flight.scene_truth is None:
            return f"flight {flight.flight_id} has no scene truth of its views"
    return None


def _on_cause(
    locate: CauseLocator,
    scoring: LocationScoring,
    ev: DatasetEvent,
    outputs: Sequence[tuple[str, Sequence[Any], Any]],
    candidates: Sequence[Any] = (),
) -> tuple[bool, ...]:
    """Per (description, frames, their scene truth): whether the description localises
    on the event's true object (a post-hoc answer grounded by the named one of the
    event's ``candidates``, as the agent does)."""
    near = ev.experience.onset_position_m
    if near is None:
        return tuple(False for _ in outputs)
    boxes = ev.truth.box_set()
    return tuple(
        on_object(locate.voxels(d, frames, truth, near, candidates), boxes, scoring)
        for d, frames, truth in outputs
    )


def evaluate_attribution(
    dataset: Dataset,
    reasoner: CauseReasoner,
    lister: HazardLister,
    config: AttributionEvalConfig | None = None,
    *,
    matcher: LabelMatcher | None = None,
    locator: CauseLocator | None = None,
    progress: Progress | None = None,
) -> AttributionResult:
    """Score both mechanisms on the dataset's attributable events (module docstring);
    ``locator`` defaults to :func:`dataset_locator`."""
    cfg = config or AttributionEvalConfig()
    match = matcher or LabelMatcher(cfg.match_similarity)
    say = progress or (lambda _msg: None)
    events = dataset.attributable_events
    if not events:
        raise ValueError(f"dataset: {dataset.index.directory} has no attributable events")
    by_id = {f.flight_id: f for f in dataset.flights}
    why_not = _unlocatable(events, by_id)
    if why_not is not None and cfg.scoring == "location":
        raise ValueError(
            f"dataset: {dataset.index.directory}: {why_not} to score locations against "
            "(built before dataset schema 2?); rebuild it, or score by name"
        )
    locate = None if why_not is not None else (locator or dataset_locator(dataset))
    robot = str(dataset.index.config.get("robot", "quadrotor"))
    flights = {e.truth.flight_id for e in events}
    listings, listed, list_failures = _listings(lister, dataset, flights, robot)
    results, post_failures = [], 0
    for i, ev in enumerate(events):
        truth = str(ev.truth.true_label)
        causes, error, latency = _post_hoc(reasoner, ev)
        post_failures += error is not None
        sources = anticipative_sources(listings.get(ev.truth.flight_id, []), ev.truth.offset_s)
        names = tuple(h.description for h, _ in sources)
        by_name = (match.correct(causes, truth), match.correct(names, truth))
        by_place: tuple[tuple[bool, ...], tuple[bool, ...]] = ((), ())
        if locate is not None:
            event_views = list(ev.views) or [k.frame for k in ev.experience.keyframes]
            flight = by_id.get(ev.truth.flight_id)
            views = {q.t_s: q.frame for q in flight.queries} if flight is not None else {}
            view_truth = flight.scene_truth if flight is not None else None
            by_place = (
                _on_cause(
                    locate,
                    cfg.location,
                    ev,
                    [(c, event_views, ev.scene_truth) for c in causes],
                    ev.experience.candidates,
                ),
                _on_cause(
                    locate,
                    cfg.location,
                    ev,
                    [(h.description, [views[t]], view_truth) for h, t in sources],
                ),
            )
        main, other = (by_place, by_name) if cfg.scoring == "location" else (by_name, by_place)
        results.append(
            EventResult(
                ev.event_id,
                ev.truth.scene,
                truth,
                causes,
                main[0],
                names,
                main[1],
                error,
                latency,
                other[0],
                other[1],
            )
        )
        say(f"{i + 1}/{len(events)} {ev.event_id}: {truth!r} -> {list(causes)}")

    def blocks(
        rs: list[EventResult], fids: set[str], key: str = "correct"
    ) -> dict[str, RankingMetrics]:
        nq = sum(len(listings[f]) for f in fids if f in listings)
        return {
            "post_hoc": ranking_metrics([getattr(r, f"post_hoc_{key}") for r in rs]),
            "anticipative": ranking_metrics(
                [getattr(r, f"anticipative_{key}") for r in rs],
                nq,
                sum(listed.get(f, 0) for f in fids),
            ),
        }

    overall = blocks(results, flights)
    by_scene = {}
    for scene in sorted({r.scene for r in results}):
        rs = [r for r in results if r.scene == scene]
        by_scene[scene] = blocks(rs, {e.truth.flight_id for e in events if e.truth.scene == scene})
    other_done = cfg.scoring == "location" or locate is not None
    return AttributionResult(
        reasoner=getattr(reasoner, "name", type(reasoner).__name__),
        lister=getattr(lister, "name", type(lister).__name__),
        post_hoc=overall["post_hoc"],
        anticipative=overall["anticipative"],
        failures={"post_hoc": post_failures, "anticipative": list_failures},
        by_scene=by_scene,
        events=tuple(results),
        scoring=cfg.scoring,
        by_other=blocks(results, flights, "other") if other_done else None,
    )
