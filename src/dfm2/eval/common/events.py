"""The events of a run in one compact, comparable form (``dfm2 demo`` and ``dfm2
replay`` both report it, so an online run and its replay can be set side by side)."""

from __future__ import annotations

from typing import Any


def event_list(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Per event of an agent summary: onset/offset [s], peak ν [m], the top cause
    (None when the reasoner named none) and the fitted field's ℓxy, ℓz [m] and
    amplitude A (None when no field was fitted)."""
    out = []
    for ev in summary.get("events", []):
        fit = ev.get("fit") or {}
        out.append(
            {
                "onset_s": ev.get("onset_s"),
                "offset_s": ev.get("offset_s"),
                "peak_nu_m": ev.get("peak_nu"),
                "cause": ev.get("cause"),
                "length_scale_xy_m": fit.get("length_scale_xy_m"),
                "length_scale_z_m": fit.get("length_scale_z_m"),
                "A": fit.get("A"),
            }
        )
    return out
