"""Wheeled-robot events for the attribution dataset (paper §VI-A: "aerial and wheeled
robotic failures"); called by :func:`dfm2.eval.attribution.dataset.build_dataset`.

Per seed in ``AttributionDatasetConfig.wheeled_seeds``: a generated corridor
(:func:`~dfm2.sim.ground.corridor_gen.generate_corridor`), a calibration run in its nominal
copy, then the plain ``dwa`` ground agent drives the mission while every frame is
kept. Events are the breaches of ν = Tr(Σ_pose) over θ (the same
:class:`~dfm2.monitor.BreachDetector` settings as the agents), each an experience
with signal kind ``"cov_trace"``, robot ``"wheeled robot"`` and candidates from every
frame of its window. Ground truth comes from the perception-degradation model's own
bookkeeping over the event: per step, the ambiguous surface with most pixels in view
(weighted by the textureless fraction) and the most saturating torch (weighted by its
saturation); the cause is the one with the largest mean weight per step if that is at
least ``MIN_WEIGHT`` (else "unexplained"); its kind is ``"textureless"`` or
``"ir"``. ``wind_mps`` holds that weight per step (the wheeled analogue of the drone's
mean wind; the drone's field name is kept so both load alike).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from dfm2.agent.stages import localisation_views
from dfm2.eval.attribution.records import (
    FlightInfo,
    GroundTruth,
    QueryRecorder,
    dataset_perception,
    with_true_boxes,
    write_event,
    write_flight,
)
from dfm2.monitor import BreachDetector, BufferConfig, DetectorConfig, FrameRingBuffer
from dfm2.reasoning.experience import build_experience, detected_candidates
from dfm2.reasoning.signal_kinds import signal_kind

ROBOT = "wheeled robot"
KIND = "cov_trace"
MIN_WEIGHT = 0.1  # mean per-step textureless fraction / saturation of a cause (else unexplained)


def _truth_of(event: Any, log: dict[str, np.ndarray], scenario: Any, world: Any, **where: Any):
    """GroundTruth of one event from the degradation model's per-step causes."""
    from dfm2.sim.ground.corridor import corridor_geometry

    t = log["t_s"]
    m = (t >= event.onset_s) & (t <= event.offset_s)
    weights: dict[tuple[str, int], float] = {}
    columns = (log[k][m] for k in ("aliasing_id", "aliasing", "torch_index", "saturation"))
    for aid, a, ti, s in zip(*columns, strict=True):
        if aid >= 0 and np.isfinite(a):
            weights[("surface", int(aid))] = weights.get(("surface", int(aid)), 0.0) + float(a)
        if ti >= 0 and np.isfinite(s):
            weights[("torch", int(ti))] = weights.get(("torch", int(ti)), 0.0) + float(s)
    n = max(int(m.sum()), 1)
    ranked = sorted(weights.items(), key=lambda kv: -kv[1])
    geo = corridor_geometry(scenario)

    def describe(key: tuple[str, int]) -> tuple[str, tuple[float, float, float], str]:
        kind, idx = key
        if kind == "torch":
            tr = scenario.torches[idx]
            return tr.label, tuple(float(v) for v in tr.position_m), "ir"
        box = idx - 2  # instance id → box of corridor_geometry
        return geo.labels[box], tuple(float(v) for v in geo.boxes.centers_m[box]), "textureless"

    best = ranked[0] if ranked and ranked[0][1] / n >= where.pop("min_weight") else None
    label, pos, kind = describe(best[0]) if best is not None else (None, None, None)
    second = describe(ranked[1][0])[0] if len(ranked) > 1 else None
    return GroundTruth(
        true_label=label,
        true_position_m=pos,
        hazard_kind=kind,
        wind_mps=float(best[1] / n) if best is not None else 0.0,
        onset_s=float(event.onset_s),
        offset_s=float(event.offset_s),
        runner_up_label=second,
        runner_up_wind_mps=float(ranked[1][1] / n) if len(ranked) > 1 else 0.0,
        **where,
    )


def add_wheeled_events(
    root: Path,
    cfg: Any,
    scenes: list[dict[str, Any]],
    flights: list[Any],
    truths: dict[str, Any],
    say: Callable[[str], None],
) -> None:
    """Drive the configured corridors (while fewer than ``cfg.max_flights`` runs exist)
    and append their scenes, runs ("flights") and events to the dataset being built
    under ``root`` (module docstring)."""
    from dfm2.agent.ground.agent import make_ground_agent
    from dfm2.eval.corridor.mission import drive_corridor
    from dfm2.sim.ground.corridor_gen import generate_corridor
    from dfm2.sim.ground.world import GroundWorld

    world = GroundWorld()
    world.scene_truth.capacity_frames = 4000  # the whole run's frames, like the buffer below
    perception = dataset_perception(cfg)
    cause_texts = perception.encode_text(list(signal_kind(KIND).mechanism_phrases))
    recorder = QueryRecorder(world, cfg.anticipative_period_s, perception, cfg)  # type: ignore[arg-type]
    try:
        for seed in cfg.wheeled_seeds:
            if len(flights) >= cfg.max_flights:
                break
            scenario = generate_corridor(int(seed))
            agent = make_ground_agent("dwa")
            buffer = FrameRingBuffer(BufferConfig(max_frames=4000))
            act = agent.act

            def keep(obs: Any, act: Any = act, buffer: FrameRingBuffer = buffer) -> Any:
                if obs.frame is not None:
                    if len(buffer) and obs.frame.t_s <= buffer.frames[-1].t_s:
                        buffer.clear()  # the mission began: its clock restarts at 0
                    buffer.push(obs.frame)
                return act(obs)

            agent.act = keep  # type: ignore[method-assign]
            run = drive_corridor(recorder, agent, scenario, int(seed))  # type: ignore[arg-type]
            fid = f"corridor-s{seed}"
            scenes.append(
                {"scene": "corridor", "seed": int(seed), "aisles": [], "threshold_m": run.theta}
            )
            log = run.log
            x = np.column_stack([log["est_pose"][:, :2], np.zeros(len(log["t_s"]))])
            a = agent.config
            det = BreachDetector(
                DetectorConfig(
                    run.theta,
                    min_duration_s=a.monitor.detector_min_duration_s,
                    merge_gap_s=a.monitor.detector_merge_gap_s,
                )
            )
            events = (
                det.detect(log["t_s"], log["cov_trace"], x, x) if np.isfinite(run.theta) else []
            )
            ids = []
            for k, ev in enumerate(events):
                eid = f"{fid}-e{k + 1}"
                where = {"scene": "corridor", "seed": int(seed), "flight_id": fid}
                gt = _truth_of(ev, log, scenario, world, min_weight=MIN_WEIGHT, **where)
                truths[eid] = with_true_boxes(gt, world.scene_truth)
                frames = buffer.frames_for_event(
                    ev, a.slow.event_pre_onset_s, a.slow.event_post_offset_s
                )
                truth = world.scene_truth.snapshot([f.t_s for f in frames])
                perception.bind(truth)
                exp = build_experience(ev, KIND, frames, perception, event_id=eid, robot=ROBOT)
                if exp.onset_position_m is not None and frames:
                    heading = float(exp.facts.get("heading_rad", 0.0))
                    views = frames[::2]
                    cands = detected_candidates(
                        views,
                        perception,
                        exp.onset_position_m,
                        heading,
                        [perception.encode_frame(f) for f in views],
                        cause_texts=cause_texts,
                    )
                    exp = replace(exp, candidates=cands)
                views = localisation_views(frames, ev.offset_s, a.slow.localisation_frames)
                write_event(root / "events" / eid, exp, truths[eid], truth, views)
                ids.append(eid)
            res = run.result
            info = FlightInfo(
                flight_id=fid,
                scene="corridor",
                seed=int(seed),
                aisle="corridor",
                outcome=res.outcome,
                duration_s=res.duration_s,
                threshold_m=run.theta,
                event_ids=tuple(ids),
            )
            flights.append(info)
            write_flight(root / "flights" / fid, info, recorder, cfg)  # type: ignore[arg-type]
            n_ok = sum(t.true_label is not None for t in truths.values())
            say(f"{fid}: {res.outcome}, {len(ids)} event(s), {n_ok} attributable so far")
    finally:
        world.close()
