"""The JSON-able facts of one run of an :class:`~dfm2.agent.dfm2_agent.ExperienceAgent`.

Keys: ``method``, ``config`` (resolved), ``calibrated``, ``theta_m``, ``calibration``,
``calibration_error``, ``events`` (onset/offset/peak ν, candidates, attribution,
localisation, fit, entry id, latency, failure), ``attributions``, ``library``
(description, encounters, voxels, ℓxy, ℓz, A, b, std(A), σ_n, N per entry),
``instances`` and ``reidentified`` (hazard instances the fast loop matched on sight,
i.e. not seeded by this run's slow loop), ``online`` (partial-fit samples and
write-backs), ``failures`` (every stage that failed, never raised), ``timings``
(mean / max agent ms per mission step, fast-loop ms per step, per-stage means,
slow-loop ms per event) and, for the pro-active baselines, ``anticipative``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from dfm2.agent.learning import field_summary

if TYPE_CHECKING:
    from dfm2.agent.dfm2_agent import ExperienceAgent

GEOMETRY_ONLY_SPACE = "geometry-only"  # placeholder feature space of a method without perception


def _mean(v: list[float]) -> float | None:
    return round(float(np.mean(v)), 3) if v else None


def _max(v: list[float]) -> float | None:
    return round(float(np.max(v)), 3) if v else None


def build_summary(agent: ExperienceAgent) -> dict[str, Any]:
    """Summary dict of the agent's current (or last) run (see module docstring)."""
    slow, fast, lib = agent.slow, agent.fast, agent.library
    events = [] if slow is None else [dict(r) for r in slow.records]
    reid = [dict(track_id=k, **v) for k, v in agent._instances.items() if not v["seeded"]]
    per_event = [r["slow_loop_ms"] for r in events if "slow_loop_ms" in r]
    failures = ([] if slow is None else list(slow.failures)) + list(agent._errors)
    library = []
    if lib.encoder_id != GEOMETRY_ONLY_SPACE:
        library = [
            {
                "entry_id": e.entry_id,
                "description": e.description,
                "encounter_count": e.encounter_count,
                "n_voxels": e.n_voxels,
                "field": field_summary(e.field),
            }
            for e in lib
        ]
    cal = agent.calibration
    out: dict[str, Any] = {
        "method": agent.config.method,
        "config": agent.config.to_dict(),
        "calibrated": agent.calibrated,
        "theta_m": None if cal is None else cal.threshold,
        "calibration": None if cal is None else cal.to_dict(),
        "calibration_error": agent.calibration_error,
        "events": events,
        "attributions": [r.get("attribution") for r in events],
        "library": library,
        "instances": list(agent._instances.values()),
        "reidentified": {"count": len(reid), "instances": reid},
        "online": {"samples": fast.fields.online_samples, "writebacks": fast.fields.writebacks},
        "failures": failures,
        "timings": {
            "agent_step_ms": _mean(agent._step_ms),
            "agent_step_max_ms": _max(agent._step_ms),
            "fast_loop_step_ms": _mean(agent._fast_ms),
            "fast_loop_step_max_ms": _max(agent._fast_ms),
            "steps": len(agent._step_ms),
            "fast_loop": fast.timings(),
            "slow_loop_ms_per_event": _mean(per_event),
        },
    }
    if fast.anticipative is not None:
        out["anticipative"] = fast.anticipative.summary()
        out["failures"] += [{"stage": "lister", "error": e} for e in fast.anticipative.failures]
    return out
