"""Cause-attribution benchmark (paper §VI-A, Table II): post-hoc vs anticipative.

Post-hoc (DFM2): each attributable event's experience goes to a
:class:`~dfm2.reasoning.base.CauseReasoner`; its ranked causes are the answer.
Anticipative (LaC / FORTRESS style): every periodic view of a flight goes to a
:class:`~dfm2.reasoning.base.HazardLister`; an event's answer is the pre-emptive
library built up to the event's offset — the union of everything listed so far,
deduplicated, ordered by confidence.

An output is *correct* if it names the true cause: equal after
:func:`normalise_label`, or MiniLM cosine ≥ ``match_similarity``. Over the N
events: precision@1 = fraction whose first output is correct; output precision =
correct outputs / all outputs; MRR = mean of 1 / rank of the first correct output
(0 if none); O_p = outputs per query (post-hoc: per event; anticipative: per
periodic call), with ``outputs_per_event`` the mean answer length. A failed query
(an exception, ``ok=False``, a lister's ``last_error``) answers nothing and is
counted in ``failures``. docs/attribution.md has the details.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import check_positive
from dfm2.eval.attribution.dataset import Dataset, DatasetEvent
from dfm2.reasoning.base import CauseReasoner, HazardLister, ListedHazard

TextEmbed = Callable[[Sequence[str]], NDArray[np.float32]]
Progress = Callable[[str], None]
_ARTICLE = re.compile(r"^(a|an|the)\s+")


@dataclass(frozen=True)
class AttributionEvalConfig:
    """match_similarity: MiniLM cosine at or above which an output names the true cause."""

    match_similarity: float = 0.8

    def __post_init__(self) -> None:
        if check_positive(self.match_similarity, "match_similarity") > 1.0:
            raise ValueError(f"match_similarity: must be in (0, 1], got {self.match_similarity}")


def normalise_label(text: str) -> str:
    """Lower case, single spaces, no leading article or trailing punctuation."""
    t = " ".join(str(text).lower().split()).strip(" .,;:!?\"'")
    return _ARTICLE.sub("", t)


class LabelMatcher:
    """Decides which outputs name the true label: equal after :func:`normalise_label`
    or cosine ≥ ``threshold`` in the MiniLM space (``embed``, default the packaged one)."""

    def __init__(self, threshold: float = 0.8, embed: TextEmbed | None = None) -> None:
        self.threshold = AttributionEvalConfig(threshold).match_similarity
        self._embed = embed

    def similarity(self, outputs: Sequence[str], truth: str) -> NDArray[np.float64]:
        """(K,) cosine of each normalised output to the normalised truth."""
        if not outputs:
            return np.zeros(0)
        if self._embed is None:
            from dfm2.perception.text import minilm_text_embedder

            self._embed = minilm_text_embedder().encode
        vec = np.asarray(self._embed([normalise_label(t) for t in (truth, *outputs)]), float)
        vec /= np.maximum(np.linalg.norm(vec, axis=1, keepdims=True), 1e-12)
        return vec[1:] @ vec[0]

    def correct(self, outputs: Sequence[str], truth: str) -> tuple[bool, ...]:
        """Per output, whether it names ``truth``."""
        exact = [normalise_label(o) == normalise_label(truth) for o in outputs]
        rest = [o for o, e in zip(outputs, exact, strict=True) if not e]
        sims = iter(self.similarity(rest, truth).tolist())
        return tuple(e or next(sims) >= self.threshold for e in exact)


@dataclass(frozen=True)
class RankingMetrics:
    """The four numbers of Table II (and the counts behind them)."""

    precision_at_1: float
    output_precision: float
    mrr: float
    outputs_per_query: float
    outputs_per_event: float
    n_events: int
    n_outputs: int
    n_correct_outputs: int
    n_queries: int


def ranking_metrics(
    correct: Sequence[Sequence[bool]],
    n_queries: int | None = None,
    n_query_outputs: int | None = None,
) -> RankingMetrics:
    """Metrics of N ranked answers; ``correct[i][k]``: output k of event i is correct.

    O_p = ``n_query_outputs / n_queries`` (default: every event is one query whose
    outputs are its answer). With no events every rate is 0.
    """
    lists = [list(map(bool, c)) for c in correct]
    n = len(lists)
    n_out = sum(len(c) for c in lists)
    n_ok = sum(sum(c) for c in lists)
    rr = [1.0 / (c.index(True) + 1) if True in c else 0.0 for c in lists]
    nq = n if n_queries is None else int(n_queries)
    nqo = n_out if n_query_outputs is None else int(n_query_outputs)
    return RankingMetrics(
        precision_at_1=sum(bool(c) and c[0] for c in lists) / n if n else 0.0,
        output_precision=n_ok / n_out if n_out else 0.0,
        mrr=float(np.mean(rr)) if n else 0.0,
        outputs_per_query=nqo / nq if nq else 0.0,
        outputs_per_event=n_out / n if n else 0.0,
        n_events=n,
        n_outputs=n_out,
        n_correct_outputs=n_ok,
        n_queries=nq,
    )


def anticipative_answer(
    listings: Sequence[tuple[float, Sequence[ListedHazard]]], until_s: float
) -> tuple[ListedHazard, ...]:
    """The pre-emptive library at ``until_s`` [s]: every hazard listed by a query at
    t_s ≤ until_s, one per normalised description (its highest confidence), ordered
    by confidence (ties: first listed first)."""
    best: dict[str, ListedHazard] = {}
    for t_s, hazards in listings:
        if t_s > until_s:
            continue
        for h in hazards:
            key = normalise_label(h.description)
            if key not in best or h.confidence > best[key].confidence:
                best[key] = h  # a replaced key keeps its first-listed position
    return tuple(sorted(best.values(), key=lambda h: -h.confidence))


@dataclass(frozen=True)
class EventResult:
    """One event's answers under both mechanisms."""

    event_id: str
    scene: str
    true_label: str
    post_hoc: tuple[str, ...]
    post_hoc_correct: tuple[bool, ...]
    anticipative: tuple[str, ...]
    anticipative_correct: tuple[bool, ...]
    post_hoc_error: str | None = None
    latency_s: float = 0.0


@dataclass(frozen=True)
class AttributionResult:
    """Both mechanisms' metrics, failures, per-scene breakdown and per-event answers."""

    reasoner: str
    lister: str
    post_hoc: RankingMetrics
    anticipative: RankingMetrics
    failures: dict[str, int]
    by_scene: dict[str, dict[str, RankingMetrics]]
    events: tuple[EventResult, ...]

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
        }
        for key in ("post_hoc", "anticipative"):
            out[key] = {**asdict(getattr(self, key)), "failures": self.failures[key]}
        out["failures"] = dict(self.failures)
        out["by_scene"] = {
            s: {k: asdict(m) for k, m in blocks.items()} for s, blocks in self.by_scene.items()
        }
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


def evaluate_attribution(
    dataset: Dataset,
    reasoner: CauseReasoner,
    lister: HazardLister,
    config: AttributionEvalConfig | None = None,
    *,
    matcher: LabelMatcher | None = None,
    progress: Progress | None = None,
) -> AttributionResult:
    """Score both mechanisms on the dataset's attributable events."""
    cfg = config or AttributionEvalConfig()
    match = matcher or LabelMatcher(cfg.match_similarity)
    say = progress or (lambda _msg: None)
    events = dataset.attributable_events
    if not events:
        raise ValueError(f"dataset: {dataset.index.directory} has no attributable events")
    robot = str(dataset.index.config.get("robot", "quadrotor"))
    flights = {e.truth.flight_id for e in events}
    listings, listed, list_failures = _listings(lister, dataset, flights, robot)
    results, post_failures = [], 0
    for i, ev in enumerate(events):
        truth = str(ev.truth.true_label)
        causes, error, latency = _post_hoc(reasoner, ev)
        post_failures += error is not None
        answer = anticipative_answer(listings.get(ev.truth.flight_id, []), ev.truth.offset_s)
        names = tuple(h.description for h in answer)
        results.append(
            EventResult(
                ev.event_id,
                ev.truth.scene,
                truth,
                causes,
                match.correct(causes, truth),
                names,
                match.correct(names, truth),
                error,
                latency,
            )
        )
        say(f"{i + 1}/{len(events)} {ev.event_id}: {truth!r} -> {list(causes)}")

    def blocks(rs: list[EventResult], fids: set[str]) -> dict[str, RankingMetrics]:
        nq = sum(len(listings[f]) for f in fids if f in listings)
        return {
            "post_hoc": ranking_metrics([r.post_hoc_correct for r in rs]),
            "anticipative": ranking_metrics(
                [r.anticipative_correct for r in rs], nq, sum(listed.get(f, 0) for f in fids)
            ),
        }

    overall = blocks(results, flights)
    by_scene = {}
    for scene in sorted({r.scene for r in results}):
        rs = [r for r in results if r.scene == scene]
        by_scene[scene] = blocks(rs, {e.truth.flight_id for e in events if e.truth.scene == scene})
    return AttributionResult(
        reasoner=getattr(reasoner, "name", type(reasoner).__name__),
        lister=getattr(lister, "name", type(lister).__name__),
        post_hoc=overall["post_hoc"],
        anticipative=overall["anticipative"],
        failures={"post_hoc": post_failures, "anticipative": list_failures},
        by_scene=by_scene,
        events=tuple(results),
    )
