"""The suite skeleton on a suite of its own: failed-trial records, settings checks,
work units run serially and in spawned workers with the same results."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import pytest

from dfm2.eval.common.executors import ProcessExecutor
from dfm2.eval.common.suite import (
    check_suite_config,
    failed_trial,
    in_method_order,
    outcome_counts,
    per_method,
)


@dataclass(frozen=True)
class Toy:
    method: str
    trial: int
    seed: int
    outcome: str
    score: float
    label: str | None
    wall_time_s: float
    error: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.outcome == "goal"


@dataclass(frozen=True)
class ToyConfig:
    trials: int = 2
    methods: tuple[str, ...] = ("a", "b")
    first_seed: int | None = 1
    library_mode: str = "carry"
    split: str = "tune"
    scenario_file: str | None = None
    workers: int = 1


def toy_job(method: str, trials: tuple[int, ...], *, report=None) -> list[Toy]:
    """A deterministic work unit: trial t of method m scores len(m) * 10 + t."""
    out = []
    for t in trials:
        r = Toy(
            method, t, t + 1, "goal" if t % 2 == 0 else "crash", len(method) * 10 + t, None, 0.0
        )
        out.append(r)
        if report is not None:
            report(r)
    return out


def test_first_seed_none_is_the_splits_first_and_a_scenario_file_needs_no_range() -> None:
    for split, first in (("tune", 1), ("test", 100_001)):
        config = ToyConfig(first_seed=None, split=split)
        check_suite_config(config)
        assert config.first_seed == first
    check_suite_config(ToyConfig(split="test", scenario_file="mine.toml"))  # seeds 1, 2: ok


def test_failed_trial_fills_required_fields() -> None:
    r = failed_trial(Toy, RuntimeError("boom"), method="a", trial=3, seed=4, wall_time_s=1.5)
    assert (r.outcome, r.error, r.label, r.notes) == ("error", "RuntimeError: boom", None, [])
    assert math.isnan(r.score) and r.wall_time_s == 1.5 and not r.success


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"trials": 0}, r"trials: must be an integer in \[1, 10000\] \(the limit, MAX_TRIALS\)"),
        ({"trials": True}, r"trials: must be an integer in \[1, 10000\]"),
        ({"trials": 10_001, "scenario_file": "x.toml"}, r"trials: .* got 10001"),
        ({"workers": 0}, r"workers: must be an integer in \[1, \d+\] \(the limit, MAX_WORKERS"),
        ({"workers": 4 * (os.cpu_count() or 1) + 1}, "MAX_WORKERS_PER_CORE × cores"),
        ({"first_seed": 0}, "first_seed: must be an integer >= 1"),
        ({"split": "validation"}, r"split: must be one of \('tune', 'test'\)"),
        ({"split": "test"}, r"first_seed: seeds 1–2 are not all in the test split"),
        ({"first_seed": 100_000}, r"seeds 100000–100001 are not all in the tune split"),
        ({"library_mode": "keep"}, "library_mode: 'fresh' or 'carry'"),
        ({"methods": ()}, "methods: need at least one method"),
    ],
)
def test_suite_settings_are_checked_by_name(bad: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        check_suite_config(ToyConfig(**bad))


def test_serial_and_spawned_runs_give_the_same_results() -> None:
    jobs = [("bb", (0, 1, 2)), ("a", (0, 1))]
    seen: list[Toy] = []
    with ProcessExecutor(1) as runner:
        serial = runner.run(toy_job, jobs, seen.append)
    assert len(seen) == 5
    with ProcessExecutor(2) as runner:
        spawned = runner.run(toy_job, jobs)
        squares = runner.map(pow, [2, 3], [2, 2])
    assert squares == [4, 9]
    ordered = in_method_order(spawned, ("a", "bb"))
    assert ordered == in_method_order(serial, ("a", "bb"))
    assert [(r.method, r.trial) for r in ordered] == [
        ("a", 0),
        ("a", 1),
        ("bb", 0),
        ("bb", 1),
        ("bb", 2),
    ]
    groups = per_method(ordered, ("a", "bb"))
    assert [(m, len(rs), len(ok)) for m, rs, ok in groups] == [("a", 2, 1), ("bb", 3, 2)]
    assert outcome_counts(ordered) == {"crash": 2, "goal": 3}
