"""Fuzzing the scenario readers (warehouse and corridor TOML): valid files spoiled by
generated edits (fuzz_mutations.py) either load into a scenario that passes
validation and round-trips, or raise a ScenarioError that names the source; never
another exception, a warning or a hang."""

from __future__ import annotations

import time

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from dfm2.sim.core.schema import ScenarioError, toml_dumps
from dfm2.sim.drone.scenario_io import WAREHOUSE_FORMAT, load_scenario
from dfm2.sim.ground.corridor_gen import generate_corridor
from dfm2.sim.ground.corridor_io import CORRIDOR_FORMAT
from fuzz_mutations import apply, apply_text, mutations, text_mutations

FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _demo_scenario():
    from dfm2.eval.warehouse.demo import demo_scenario_path

    return load_scenario(demo_scenario_path())


FORMATS = {
    "warehouse": (WAREHOUSE_FORMAT, _demo_scenario),
    "corridor": (CORRIDOR_FORMAT, lambda: generate_corridor(1)),
}
VALID = {name: fmt.to_dict(make()) for name, (fmt, make) in FORMATS.items()}


def _check(fmt, text: str) -> None:
    """Load ``text``: a valid scenario round-trips, a bad one is a ScenarioError."""
    t0 = time.perf_counter()
    try:
        scenario = fmt.loads(text, source="fuzz.toml")
    except ScenarioError as exc:
        assert str(exc).startswith("fuzz.toml: "), str(exc)
        assert "Traceback" not in str(exc)
        event("refused")
    else:
        event("loaded")
        assert type(scenario) is fmt.cls
        assert fmt.loads(fmt.dumps(scenario)) == scenario
    assert time.perf_counter() - t0 < 2.0


@pytest.mark.parametrize("kind", sorted(FORMATS))
def test_the_valid_files_load(kind) -> None:
    fmt, make = FORMATS[kind]
    assert fmt.loads(toml_dumps(VALID[kind])) == make()


@pytest.mark.parametrize("kind", sorted(FORMATS))
@FUZZ
@given(st.data())
def test_spoiled_scenario_data_is_a_scenario_error(kind, data) -> None:
    doc = VALID[kind]
    edits = data.draw(st.lists(mutations(doc), min_size=1, max_size=3), label="edits")
    spoiled = apply(doc, edits)
    try:
        text = toml_dumps(spoiled)
    except TypeError:  # a shape the TOML emitter cannot write (a list of mixed tables)
        return
    _check(FORMATS[kind][0], text)


@pytest.mark.parametrize("kind", sorted(FORMATS))
@FUZZ
@given(st.data())
def test_spoiled_scenario_text_is_a_scenario_error(kind, data) -> None:
    text = toml_dumps(VALID[kind])
    edit = data.draw(text_mutations(), label="edit")
    _check(FORMATS[kind][0], apply_text(text, edit, syntax="toml"))


@FUZZ
@given(st.text(max_size=200))
def test_arbitrary_text_is_a_scenario_error(text) -> None:
    with pytest.raises(ScenarioError):
        WAREHOUSE_FORMAT.loads(text)
