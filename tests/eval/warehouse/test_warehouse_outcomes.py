"""Where crashes happen, and the not-fooled-twice rate (eval/warehouse/outcomes.py)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from dfm2.eval.warehouse.outcomes import (
    OUTCOME_COLUMNS,
    crash_site,
    outcome_breakdown,
    outcome_cells,
    outcome_table,
)

HAZARDS = np.array([[10.0, 0.0, 1.5], [25.0, 0.0, 1.5]])  # met in this order flying +x


def _path(x_end: float, y: float = 0.0) -> np.ndarray:
    xs = np.linspace(0.0, x_end, 200)
    return np.stack([xs, np.full_like(xs, y), np.full_like(xs, 1.5)], axis=1)


def test_a_crash_is_placed_at_the_first_or_a_later_hazard_or_none() -> None:
    assert crash_site(_path(9.0), HAZARDS) == "first hazard"
    assert crash_site(_path(24.0), HAZARDS) == "later hazard"
    assert crash_site(_path(17.5), HAZARDS) == "no hazard near"  # between the two
    assert crash_site(_path(5.0), HAZARDS) == "no hazard near"  # before any
    assert crash_site(_path(9.0), np.zeros((0, 3))) == "no hazard near"
    # the order met decides, not the order listed
    assert crash_site(_path(9.0), HAZARDS[::-1]) == "first hazard"


def test_a_hazard_met_first_from_the_side_is_the_first_even_when_listed_later() -> None:
    side = np.array([[30.0, 0.0, 1.5], [3.0, 3.0, 1.5]])  # the second is beside the start
    assert crash_site(_path(29.0), side) == "later hazard"
    assert crash_site(_path(2.0), side) == "first hazard"


def _trial(outcome: str, site: str | None = None) -> SimpleNamespace:
    return SimpleNamespace(outcome=outcome, crash_site=site)


def test_the_breakdown_counts_every_outcome_and_the_rate_excludes_first_hazard_crashes() -> None:
    rs = [
        *(_trial("goal") for _ in range(7)),
        _trial("crash", "first hazard"),
        _trial("crash", "first hazard"),
        _trial("crash", "later hazard"),
        _trial("timeout"),
    ]
    b = outcome_breakdown(rs)
    assert b["outcomes"]["goal"] == 7 and b["outcomes"]["crash"] == 3
    assert b["outcomes"]["timeout"] == 1 and b["outcomes"]["error"] == 0
    assert b["crash_sites"] == {"first hazard": 2, "later hazard": 1, "no hazard near": 0}
    assert b["not_fooled_twice"] == 7 / 9  # 11 trials, 2 fooled at once, 7 of the rest goals
    cells = outcome_cells(b)
    assert len(cells) == len(OUTCOME_COLUMNS) and cells[0] == "7" and cells[-1] == "78 %"
    table = outcome_table({"methods": {"dfm2": b}})
    assert "| dfm2 | 7 | 2 | 1 | 0 | 1 | 0 | 0 | 78 % |" in table


def test_every_trial_fooled_at_once_has_no_rate() -> None:
    b = outcome_breakdown([_trial("crash", "first hazard")])
    assert b["not_fooled_twice"] is None and outcome_cells(b)[-1] == "–"
