"""Checked stages of the slow loop: cause localisation and field acceptance.

Each stage raises :class:`StageError` naming itself when its result must not enter
the danger library; :class:`~dfm2.agent.slow_loop.SlowLoop` records the message in
the event's record and carries on.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.agent.config import AgentConfig
from dfm2.agent.hazard_map import cell_consistent_depth
from dfm2.disturbance import VoxelKernelField
from dfm2.monitor.buffer import Frame
from dfm2.monitor.events import AdversityEvent
from dfm2.perception import DenseFeatures
from dfm2.perception.localisation import CauseLocalisation, LocalisationConfig, localise_cause
from dfm2.reasoning.base import Attribution, Candidate


class StageError(Exception):
    """A slow-loop stage refused its result; ``stage`` names it (``"skip"``: the
    event was deliberately not processed, which is not a failure)."""

    def __init__(self, stage: str, message: str) -> None:
        super().__init__(message)
        self.stage = stage

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        # pickled by its own arguments, so it crosses a process pool intact
        return type(self), (self.stage, str(self))


def attribution_record(att: Attribution) -> dict[str, Any]:
    """JSON-able form of a reasoner's answer."""
    return {
        "backend": att.backend,
        "ok": bool(att.ok),
        "latency_s": float(att.latency_s),
        "error": att.error,
        "causes": [
            {"description": rc.description, "confidence": round(rc.confidence, 4)}
            for rc in att.causes
        ],
    }


def _consistent(features: DenseFeatures, frame: Frame) -> tuple[DenseFeatures, Frame]:
    """The frame with silhouette-smearing pixels invalidated (:func:`cell_consistent_depth`)."""
    depth = cell_consistent_depth(frame.depth_m, features.stride_px)
    return features, Frame(frame.t_s, frame.rgb, depth, frame.K, frame.T_world_cam)


def localisation_views(frames: Sequence[Frame], offset_s: float, n: int) -> list[Frame]:
    """The event frames cause localisation looks at: up to ``n`` evenly spaced frames
    of those captured up to the event's offset [s] (all frames if none is)."""
    window = [f for f in frames if f.t_s <= offset_s] or list(frames)
    if not window:
        return []
    pick = np.unique(np.linspace(0, len(window) - 1, min(n, len(window))).round().astype(int))
    return [window[i] for i in pick]


def cause_query(
    description: str,
    candidates: Sequence[Candidate],
    encode_text: Callable[[Sequence[str]], NDArray[np.float32]],
) -> NDArray[np.float32]:
    """(D,) unit vector a named cause is localised with (Eq. 2's query): the named
    candidate's own appearance when the reasoner named one perception measured (what
    the robot saw of it, whatever it is called — an unfamiliar name grounds as well as
    a familiar one), else the description's text embedding."""
    for c in candidates:
        if c.label == description and c.appearance is not None:
            v = np.asarray(c.appearance, dtype=np.float32)
            return v / max(float(np.linalg.norm(v)), 1e-12)
    return np.asarray(encode_text([description])[0], dtype=np.float32)


def localise_description(
    text_embedding: NDArray[np.float32],
    keyframes: Sequence[tuple[DenseFeatures, Frame]],
    near_m: NDArray[np.float64],
    config: AgentConfig,
) -> tuple[CauseLocalisation, float]:
    """Eq. 2 localisation of a description (its text embedding (D,)) on keyframes, the
    cluster nearest ``near_m`` (3,) [m, world] kept; returns it and the s_p threshold.

    Depth is restricted to each cell's majority surface; the threshold is
    max(``localisation_threshold``, ``localisation_relative`` × best cell s_p), at most
    0.99. The agent's slow loop localises with it (:func:`localise_event`), and so
    does the attribution benchmark when it checks where a named cause is.
    """
    c = config
    pairs = [_consistent(f, fr) for f, fr in keyframes]
    best = max(float(np.max(f.features @ text_embedding)) for f, _ in pairs)
    thr = min(max(c.slow.localisation_threshold, c.slow.localisation_relative * best), 0.99)
    loc_cfg = LocalisationConfig(
        thr,
        c.perception.voxel_size_m,
        max_range_m=c.perception.max_range_m,
        min_cluster_share=c.slow.localisation_min_cluster_share,
    )
    return localise_cause(text_embedding, pairs, np.asarray(near_m, dtype=float), loc_cfg), thr


def localise_event(
    description: str,
    text_embedding: NDArray[np.float32],
    keyframes: Sequence[tuple[DenseFeatures, Frame]],
    event: AdversityEvent,
    onset_position_m: NDArray[np.float64] | None,
    config: AgentConfig,
    rec: dict[str, Any],
) -> CauseLocalisation:
    """:func:`localise_description` of ``description`` on the event's keyframes,
    around where the breach began, checked: the cause voxels are refused when
    absent, wider than ``max_cause_extent_m`` or farther than ``max_cause_distance_m``
    from every position of the event. Facts go into ``rec["localisation"]``.
    """
    c = config
    x_obs = event.samples.x_obs
    onset = x_obs[0] if x_obs is not None else onset_position_m
    if onset is None:
        raise StageError("localise", "the event has no position to localise around")
    loc, thr = localise_description(text_embedding, keyframes, onset, config)
    info: dict[str, Any] = {
        "threshold": round(thr, 4),
        "n_pixels": loc.n_pixels,
        "n_voxels": len(loc.voxel_centers_m),
        "n_clusters": loc.n_clusters,
        "mean_similarity": round(loc.mean_similarity, 4),
    }
    rec["localisation"] = info
    if not loc.ok:
        raise StageError("localise", f"no cause voxels for {description!r} in the event frames")
    V = loc.voxel_centers_m
    extent = float(np.max(np.ptp(V[:, :2], axis=0)))
    info["extent_m"] = round(extent, 3)
    found = f"the {description!r} found"
    _at_most(
        extent,
        c.slow,
        "max_cause_extent_m",
        f"{found} spans {extent:.1f} m",
        ": structure, not a localisable hazard",
    )
    path = x_obs if x_obs is not None else np.asarray(onset, dtype=float)[None]
    gap = float(np.min(np.linalg.norm(V[:, None] - path[None], axis=2)))
    info["distance_m"] = round(gap, 3)
    _at_most(gap, c.slow, "max_cause_distance_m", f"{found} is {gap:.1f} m from the event")
    return loc


def _at_most(value: float, settings: Any, limit: str, what: str, why: str = "") -> None:
    """A localise-stage error ``"{what} (> {limit}=…){why}"`` when ``value`` exceeds
    the setting named ``limit``."""
    bound = getattr(settings, limit)
    if value > bound:
        raise StageError("localise", f"{what} (> {limit}={bound}){why}")


def check_field(
    description: str,
    field: VoxelKernelField,
    X_m: NDArray[np.float64],
    theta: float,
    config: AgentConfig,
    rec: dict[str, Any],
) -> None:
    """Refuse a field that does not explain the breach: A ≤ 0, its largest excess
    over its floor on the event's samples X (N, 3) below ``min_field_excess`` × θ,
    or a floor b below −max(``min_field_excess`` × θ, half that excess): ν ≥ 0, so
    a clearly negative floor means no sample lies outside the field's reach and
    nothing was localised (measured: a wrongly blamed cable reel, b = −0.41 against
    an excess of 0.77, ℓxy = 3.9 m; a real fan, b = −0.14 against 0.70, R² 0.83)."""
    k = config.fit.min_field_excess
    excess = float(np.max(field.predict(X_m)) - field.offset_)
    rec.setdefault("fit", {})["peak_excess"] = excess
    if field.offset_ < -max(k * theta, 0.5 * excess):
        raise StageError(
            "fit",
            f"the field fitted to {description!r} has a negative floor b={field.offset_:.3f}: "
            "no sample lies outside its influence, so it is not localised",
        )
    if not field.intensity_ > 0 or excess < k * theta:
        raise StageError(
            "fit",
            f"the field fitted to {description!r} predicts at most {excess:.3f} above its "
            f"floor at the event (A={field.intensity_:.3g}): it does not explain a breach",
        )
