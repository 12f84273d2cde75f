"""How warehouse trials end, and where the crashes happen.

A method's survival says how often it fails; the breakdown says how. Every trial
ends as ``goal``, ``crash``, ``out_of_bounds``, ``timeout`` (no progress for the
stall limit, or the time limit) or ``error`` (the trial broke). A crash is placed by
:func:`crash_site` relative to the hazards the robot met on its way:

* ``"first hazard"`` — within ``HAZARD_NEAR_M`` of the first hazard the robot came
  that close to (a method that cannot anticipate meets this one unprepared);
* ``"later hazard"`` — near another hazard (one met after the first: what a method
  that learns from its first encounter should survive);
* ``"no hazard near"`` — no hazard within ``HAZARD_NEAR_M`` (the method's own
  flying: a keep-out squeezing it into a rack, a detour into clutter).

The *not-fooled-twice rate* is the share of goals among the trials that got past
their first hazard (every trial but the first-hazard crashes): how well a method
does once it has met, and lived through, one hazard.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

HAZARD_NEAR_M = 4.0  # horizontal distance [m]: a fan's jet crosses a 3.8 m aisle
CRASH_SITES = ("first hazard", "later hazard", "no hazard near")
OUTCOMES = ("goal", "crash", "out_of_bounds", "timeout", "error")


def crash_site(
    positions_m: NDArray[np.float64],
    hazard_positions_m: NDArray[np.float64],
    near_m: float = HAZARD_NEAR_M,
) -> str:
    """Where a crashed flight ended (module docstring): ``positions_m`` (T, 3) the
    flown path, its last row the crash; ``hazard_positions_m`` (H, 3) the hazards."""
    P = np.asarray(positions_m, dtype=float).reshape(-1, 3)[:, :2]
    Hz = np.asarray(hazard_positions_m, dtype=float).reshape(-1, 3)[:, :2]
    if not len(P) or not len(Hz):
        return "no hazard near"
    d = np.linalg.norm(P[:, None, :] - Hz[None, :, :], axis=2)  # (T, H)
    near = d <= near_m
    at_crash = np.flatnonzero(near[-1])
    if not at_crash.size:
        return "no hazard near"
    first_met = int(np.argmin(np.where(near.any(axis=0), near.argmax(axis=0), len(P))))
    return "first hazard" if first_met in at_crash.tolist() else "later hazard"


def outcome_breakdown(results: Sequence[Any]) -> dict[str, Any]:
    """Per-method JSON of how its trials ended: ``outcomes`` {outcome: trials} (every
    outcome of :data:`OUTCOMES`, zeros included) and ``crash_sites`` {site: crashes}."""
    outcomes = {o: sum(r.outcome == o for r in results) for o in OUTCOMES}
    for r in results:  # an outcome this module does not know is still counted
        outcomes.setdefault(r.outcome, sum(x.outcome == r.outcome for x in results))
    sites = {s: sum(r.crash_site == s for r in results) for s in CRASH_SITES}
    past_first = len(results) - sites["first hazard"]
    not_fooled = outcomes["goal"] / past_first if past_first else None
    return {"outcomes": outcomes, "crash_sites": sites, "not_fooled_twice": not_fooled}


OUTCOME_COLUMNS = (
    "Goal",
    "Crash: first hazard",
    "Crash: later hazard",
    "Crash: no hazard near",
    "Timeout",
    "Out of bounds",
    "Error",
    "Not fooled twice",
)


def outcome_cells(method_summary: dict[str, Any]) -> list[str]:
    """One method's trial counts (and not-fooled-twice rate, %) in the order of
    :data:`OUTCOME_COLUMNS`."""
    o, c = method_summary["outcomes"], method_summary["crash_sites"]
    counts = [o["goal"], *(c[k] for k in CRASH_SITES), o["timeout"], o["out_of_bounds"], o["error"]]
    rate = method_summary.get("not_fooled_twice")
    return [str(v) for v in counts] + ["–" if rate is None else f"{100 * rate:.0f} %"]


def outcome_table(summary: dict[str, Any]) -> str:
    """The outcome breakdown of a bench summary as Markdown, a row per method."""
    head = "| Method | " + " | ".join(OUTCOME_COLUMNS) + " |\n"
    head += "|---" * (len(OUTCOME_COLUMNS) + 1) + "|\n"
    rows = [
        f"| {m} | " + " | ".join(outcome_cells(s)) + " |" for m, s in summary["methods"].items()
    ]
    return head + "\n".join(rows) + "\n"
