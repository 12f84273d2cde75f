"""The one registry rule behind methods, fit targets and hazard terms."""

from __future__ import annotations

import pytest

from dfm2.agent import HAZARD_TERMS, METHODS
from dfm2.agent.ground import GROUND_METHODS
from dfm2.agent.registry import Registry
from dfm2.agent.targets import FIT_TARGETS, PeakTarget, make_fit_target, register_fit_target


def test_a_registry_adds_checks_and_refuses_by_its_own_names() -> None:
    reg: Registry[int] = Registry(
        "shape",
        {"one": 1},
        kind="shape",
        arg="size",
        expected="an int",
        accepts=lambda v: isinstance(v, int),
        hint=" (see docs)",
    )
    assert isinstance(reg, dict) and reg.lookup("one") == 1
    reg.add("two", 2)
    assert sorted(reg) == ["one", "two"]
    with pytest.raises(
        ValueError, match=r"^shape: 'two' is already registered \(pass overwrite=True\)$"
    ):
        reg.add("two", 3)
    reg.add("two", 3, overwrite=True)
    assert reg["two"] == 3
    with pytest.raises(ValueError, match=r"^name: must be a non-empty string, got ' '$"):
        reg.add(" ", 4)
    with pytest.raises(ValueError, match=r"^size: must be an int, got 'x'$"):
        reg.add("x", "x")  # type: ignore[arg-type]
    msg = r"^where: unknown shape 'nope'; known: \['one', 'two'\] \(see docs\)$"
    with pytest.raises(ValueError, match=msg):
        reg.lookup("nope", "where")
    with pytest.raises(ValueError, match=r"^shape: unknown shape \['one'\]"):
        reg.lookup(["one"])  # unhashable: refused like any unknown name


def test_the_agent_registries_keep_their_messages() -> None:
    assert {"peak", "nu"} <= set(FIT_TARGETS) and "field" in HAZARD_TERMS
    assert "dfm2" in METHODS and set(GROUND_METHODS) == {"dwa", "dwa+dfm2"}
    with pytest.raises(ValueError, match=r"^fit\.fit_target: unknown fit target 'x'; known: \["):
        make_fit_target("x", None, "fit.fit_target")
    with pytest.raises(ValueError, match="^factory: must be callable, got 3$"):
        register_fit_target("three", 3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="^fit_target: 'peak' is already registered"):
        register_fit_target("peak", PeakTarget)
    with pytest.raises(
        ValueError, match=r"^method: unknown 'nope'; known: \['dwa', 'dwa\+dfm2'\]$"
    ):
        GROUND_METHODS.lookup("nope")
