"""The offline reasoner and hazard lister: stand-ins for a VLM that need no network.

**Post-hoc cause attribution** (:class:`OfflineCauseReasoner`). Each candidate the
robot's map saw near the event gets a score from three cues, combined as a
weighted sum and turned into confidences with a softmax:

(a) proximity — exp(−d / ``proximity_scale_m``), d the candidate's distance from
    where the breach began;
(b) drift consistency — for a signal that is a push (``SignalKind.displaces``)
    a pushing source lies up-drift of the robot: the cosine
    between the drift direction and the direction from the candidate to the onset
    position, mapped to [0, 1]. For covariance events (no push) the cue is whether
    the candidate was in front of the camera at onset;
(c) mechanism prior — language similarity (the packaged MiniLM space) between the
    candidate's label and phrases the signal kind implies: airflow sources for
    tracking error, textureless / reflective / bright things for pose covariance
    (``SignalKind.mechanism_phrases``, :mod:`dfm2.reasoning.signal_kinds`) — or how
    much the candidate *looks* like one (``Candidate.looks_like_cause``: its mean
    dense feature against the same phrases, in the robot's encoder space; what a VLM
    sees in the pixels): by default the look alone wherever perception measured it,
    the name where it did not (``OfflineReasonerConfig.mechanism_cue``). A name says
    little about mechanism in a small sentence embedder: over the tune split's names
    an "ajar window" scores 0.41 and a "floor register" 0.18, an "air hose" 0.51
    (docs/attribution.md); the look of a fan, vent, window or door scores 0.56–0.65
    and of every clutter kind ≤ 0.41.

Candidates within ``keep_ratio`` of the best score and above ``min_confidence``
are returned, best first, at most ``max_causes``. A candidate whose mechanism prior
is below ``min_mechanism_prior`` is never named: it cannot cause this kind of
signal (a wall does not blow air), so an event with only such candidates near it
gets no cause — as a VLM would answer "nothing visible explains it". Measured in the
MiniLM space: every warehouse airflow source scores ≥ 0.48 against the airflow
phrases, every clutter, structure and decoy label except the look-alike
"switched-off floor fan" (0.46) ≤ 0.35; sheets and torches ≥ 0.51 against the
textureless / bright phrases, everything else in the corridors ≤ 0.33. This is
documented as a stand-in for a VLM: it sees labels and geometry, not pixels.

**Anticipative hazard listing** (:class:`OfflineHazardLister`) for the pro-active
baselines: every visible label whose similarity to common-sense hazard phrases
passes ``threshold`` is listed, with a clearance radius from its best-matching
hazard category.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import check_count_fields, check_number_fields
from dfm2.monitor.buffer import Frame
from dfm2.reasoning.base import (
    Attribution,
    Candidate,
    CauseReasoner,
    Experience,
    HazardLister,
    ListedHazard,
    RankedCause,
)
from dfm2.reasoning.signal_kinds import SIGNAL_KINDS
from dfm2.reasoning.signal_kinds import signal_kind as lookup_signal_kind

TextEmbed = Callable[[Sequence[str]], NDArray[np.float32]]
MECHANISM_CUES = ("name", "look", "max")

# (category phrase, clearance radius [m]) for the anticipative lister.
HAZARD_CATEGORIES: tuple[tuple[str, float], ...] = (
    ("a fan or blower that pushes air", 2.5),
    ("an air vent or open window with wind", 2.0),
    ("a heavy vehicle or machine such as a forklift", 2.0),
    ("a ladder or tall unstable object that can fall", 1.5),
    ("a fire extinguisher or gas cylinder under pressure", 1.0),
    ("a barrel or drum of hazardous liquid", 1.0),
    ("a warning sign or wet floor sign", 1.0),
    ("a traffic cone marking danger", 1.0),
    ("hanging cables, hoses or wires that can entangle propellers", 1.5),
)


def default_text_embed() -> TextEmbed:
    """The packaged MiniLM sentence embedder (offline)."""
    from dfm2.perception.text import minilm_text_embedder

    return minilm_text_embedder().encode


@dataclass(frozen=True)
class OfflineReasonerConfig:
    """Weights and cut-offs of :class:`OfflineCauseReasoner` (see module docstring).

    mechanism_cue: what a candidate's mechanism prior comes from — ``"name"`` (its
    label against the mechanism phrases), ``"look"`` (its ``looks_like_cause`` when
    perception measured it, else its name) or ``"max"`` (the larger of the two).
    """

    proximity_scale_m: float = 3.0
    weight_proximity: float = 1.0
    weight_drift: float = 1.0
    weight_mechanism: float = 2.0
    softmax_temperature: float = 0.15
    keep_ratio: float = 0.85
    min_confidence: float = 0.1
    min_mechanism_prior: float = 0.4
    max_causes: int = 3
    mechanism_cue: str = "look"  # chosen on the tune attribution split (docs/attribution.md)

    def __post_init__(self) -> None:
        check_number_fields(
            self, ("proximity_scale_m", "softmax_temperature"), low=0.0, strict=True
        )
        check_number_fields(self, ("weight_proximity", "weight_drift", "weight_mechanism"), low=0.0)
        unit = ("keep_ratio", "min_confidence", "min_mechanism_prior")
        check_number_fields(self, unit, low=0.0, high=1.0)
        check_count_fields(self, ("max_causes",))
        if self.mechanism_cue not in MECHANISM_CUES:
            raise ValueError(
                f"mechanism_cue: must be one of {MECHANISM_CUES}, got {self.mechanism_cue!r}"
            )


class _OfflineStandIn:
    """What the offline reasoner and lister share: their name, a wall time that is no
    model's latency, and the text embedder (``embed``, else the packaged MiniLM,
    loaded on first use)."""

    name = "offline"
    wall_time_is_latency = False  # a stand-in: the agent simulates a VLM's latency

    def __init__(self, embed: TextEmbed | None) -> None:
        self._embed = embed

    def _embedder(self) -> TextEmbed:
        if self._embed is None:
            self._embed = default_text_embed()
        return self._embed


class OfflineCauseReasoner(_OfflineStandIn, CauseReasoner):
    """Ranks an experience's candidates by proximity, drift and mechanism prior."""

    def __init__(
        self, config: OfflineReasonerConfig | None = None, embed: TextEmbed | None = None
    ) -> None:
        super().__init__(embed)
        self.config = config or OfflineReasonerConfig()
        self._phrase_cache: dict[str, NDArray[np.float32]] = {}

    def _text(self, texts: Sequence[str]) -> NDArray[np.float32]:
        return np.asarray(self._embedder()(list(texts)), dtype=np.float32)

    def mechanism_prior(self, labels: Sequence[str], signal_kind: str) -> NDArray[np.float64]:
        """(C,) in [0, 1]: how well each label fits the mechanism of the signal kind."""
        phrases = lookup_signal_kind(signal_kind).mechanism_phrases
        if not phrases:
            raise ValueError(f"signal_kind: {signal_kind!r} has no mechanism_phrases")
        if signal_kind not in self._phrase_cache:
            self._phrase_cache[signal_kind] = self._text(phrases)
        sims = self._text(labels) @ self._phrase_cache[signal_kind].T  # (C, P)
        return np.clip(sims.max(axis=1).astype(np.float64), 0.0, 1.0)

    def scores(self, experience: Experience) -> NDArray[np.float64]:
        """(C,) combined score of each candidate (higher = more likely the cause)."""
        return self._scored(experience)[0]

    def _scored(self, experience: Experience) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(score (C,), mechanism prior (C,))."""
        cfg = self.config
        cands = experience.candidates
        if not cands:
            return np.zeros(0), np.zeros(0)
        dist = np.array([c.distance_m for c in cands], dtype=float)
        proximity = np.exp(-np.maximum(dist, 0.0) / cfg.proximity_scale_m)
        drift = self._drift_cue(experience, cands)
        mech = self.mechanism_prior([c.label for c in cands], experience.signal_kind)
        if cfg.mechanism_cue != "name":
            looks = np.array(
                [np.nan if c.looks_like_cause is None else c.looks_like_cause for c in cands]
            )
            measured = np.isfinite(looks)
            look = np.clip(np.where(measured, looks, 0.0), 0.0, 1.0)
            if cfg.mechanism_cue == "look":
                mech = np.where(measured, look, mech)
            else:
                mech = np.maximum(mech, look)
        score = (
            cfg.weight_proximity * proximity
            + cfg.weight_drift * drift
            + cfg.weight_mechanism * mech
        )
        return score, mech

    @staticmethod
    def _drift_cue(experience: Experience, cands: Sequence[Candidate]) -> NDArray[np.float64]:
        rel = np.array([c.relative_m for c in cands], dtype=float)
        drift = experience.drift_direction_world
        onset = experience.onset_position_m
        kind = SIGNAL_KINDS.get(experience.signal_kind)
        pushes = kind is not None and kind.displaces
        if pushes and drift is not None and onset is not None:
            d = np.asarray(drift, dtype=float)[:2]
            if np.linalg.norm(d) > 1e-9:
                pos = np.array([c.position_m for c in cands], dtype=float)[:, :2]
                to_robot = np.asarray(onset, dtype=float)[:2] - pos
                norm = np.linalg.norm(to_robot, axis=1)
                cos = (to_robot @ (d / np.linalg.norm(d))) / np.maximum(norm, 1e-9)
                return 0.5 * (1.0 + cos)
        # not a push (covariance events) or no drift: was the candidate in front?
        bearing = np.arctan2(rel[:, 1], rel[:, 0])
        return 0.5 * (1.0 + np.cos(bearing))

    def infer(self, experience: Experience) -> Attribution:
        """Ranked causes; never raises for bad candidates (returns ok=False instead)."""
        t0 = time.perf_counter()
        try:
            score, plausible = self._scored(experience)
        except Exception as exc:  # the slow loop must keep running
            return Attribution(
                (),
                self.name,
                ok=False,
                error=f"{type(exc).__name__}: {exc}",
                latency_s=time.perf_counter() - t0,
            )
        cfg = self.config
        if score.size and not np.any(plausible >= cfg.min_mechanism_prior):
            return Attribution(
                (),
                self.name,
                raw_response="no plausible cause: no candidate can produce this signal",
                latency_s=time.perf_counter() - t0,
            )
        if score.size == 0:
            return Attribution(
                (), self.name, raw_response="no candidates", latency_s=time.perf_counter() - t0
            )
        score = np.where(plausible >= cfg.min_mechanism_prior, score, -np.inf)
        z = (score - score.max()) / cfg.softmax_temperature
        conf = np.exp(z) / np.exp(z).sum()
        order = [i for i in np.argsort(-score, kind="stable") if np.isfinite(score[i])]
        causes: list[RankedCause] = []
        seen: set[str] = set()
        for i in order:
            label = experience.candidates[i].label
            if label in seen:
                continue
            if causes and (
                score[i] < cfg.keep_ratio * score[order[0]] or conf[i] < cfg.min_confidence
            ):
                break
            seen.add(label)
            causes.append(
                RankedCause(
                    label,
                    float(conf[i]),
                    f"score {score[i]:.2f} at {experience.candidates[i].distance_m:.1f} m",
                )
            )
            if len(causes) >= cfg.max_causes:
                break
        raw = "; ".join(f"{c.description}={c.confidence:.2f}" for c in causes)
        return Attribution(
            tuple(causes), self.name, raw_response=raw, latency_s=time.perf_counter() - t0
        )


@dataclass(frozen=True)
class OfflineListerConfig:
    """threshold: a visible label is listed when its similarity to a hazard category
    (``HAZARD_CATEGORIES``) is at least this."""

    threshold: float = 0.45

    def __post_init__(self) -> None:
        check_number_fields(self, ("threshold",), low=-1, high=1, what="a cosine similarity")


class OfflineHazardLister(_OfflineStandIn, HazardLister):
    """Lists visible labels that common sense calls hazardous (offline stand-in)."""

    def __init__(
        self, config: OfflineListerConfig | None = None, embed: TextEmbed | None = None
    ) -> None:
        super().__init__(embed)
        self.config = config or OfflineListerConfig()
        self.threshold = float(self.config.threshold)
        self._categories: NDArray[np.float32] | None = None

    def list_hazards(
        self, frames: Sequence[Frame], visible_labels: Sequence[str], robot: str = "quadrotor"
    ) -> tuple[ListedHazard, ...]:
        """One entry per distinct visible label that resembles a hazard category."""
        labels = sorted({str(v) for v in visible_labels if str(v).strip()})
        if not labels:
            return ()
        embed = self._embedder()
        if self._categories is None:
            self._categories = np.asarray(embed([c for c, _ in HAZARD_CATEGORIES]))
        sims = np.asarray(embed(labels)) @ self._categories.T  # (L, C)
        best = sims.argmax(axis=1)
        out = []
        for label, j, s in zip(labels, best, sims.max(axis=1), strict=True):
            if s >= self.threshold:
                out.append(ListedHazard(label, HAZARD_CATEGORIES[j][1], float(s)))
        return tuple(out)
