"""The planner decides as it did when its decisions were recorded (commit 3adf762).

``recorded_planning_problems.py`` builds the problems from seeds and documents how
to regenerate ``data/recorded_choices.json``. A speed-up of the planner must leave
every choice identical and every cost equal to float rounding (1e-9 relative).
"""

from __future__ import annotations

import json
from typing import Any

import pytest
from recorded_planning_problems import (
    DATA_PATH,
    LOOP_SEEDS,
    N_PROBLEMS,
    TERMS,
    build_problem,
    loop_record,
    plan_record,
)

RECORDED: dict[str, Any] = json.loads(DATA_PATH.read_text())["problems"]
EXACT = ("status", "n_feasible", "n_collision", "n_altitude", "n_forbidden", "index", "name")


def close(value: float) -> Any:
    return pytest.approx(value, rel=1e-9, abs=1e-12)


def test_the_recording_covers_every_seed_and_the_fallbacks() -> None:
    assert sorted(map(int, RECORDED)) == list(range(N_PROBLEMS))
    statuses = {r["status"] for r in RECORDED.values()}
    assert {"ok", "stop", "blocked"} <= statuses
    assert sum(r.get("squeeze", 0.0) > 0 for r in RECORDED.values()) >= 5  # fields near shelves
    assert all(RECORDED[str(s)]["loop"] for s in LOOP_SEEDS)


@pytest.mark.parametrize("seed", range(N_PROBLEMS))
def test_same_choice_and_cost_as_recorded(seed: int) -> None:
    want, problem = RECORDED[str(seed)], build_problem(seed)
    got = plan_record(problem)
    assert {k: got.get(k) for k in EXACT} == {k: want.get(k) for k in EXACT}
    for term in (*TERMS, "min_clearance_m", "clearance_sum_m"):
        if term in want:
            assert got[term] == close(want[term]), term
    assert [i for i, _ in got["best5"]] == [i for i, _ in want["best5"]]
    assert [c for _, c in got["best5"]] == [close(c) for _, c in want["best5"]]
    if seed in LOOP_SEEDS:
        loop = loop_record(problem)
        assert [r[:2] for r in loop] == [r[:2] for r in want["loop"]]
        assert [r[2] for r in loop] == [close(r[2]) for r in want["loop"]]
