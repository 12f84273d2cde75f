"""Every config dataclass in dfm2 refuses NaN and ±inf in each of its float fields.

The config classes are discovered (every dataclass named ``*Config`` or ``*Options``
defined in a dfm2 module), so a new one is checked without being listed here. Each
float field — a ``float`` (or ``float | None``, ``float | X``) or a tuple of floats,
nested or not — is set in turn to NaN, +inf and -inf (one tuple element at a time),
and the config must raise ``ValueError`` whose message names the field. NaN passes
every comparison (``not nan > 0`` is the only safe form), so a range check alone
lets it through.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import pkgutil
import types
import typing
from collections.abc import Iterator
from typing import Any

import pytest

import dfm2

# Classes with required arguments: a valid value for each.
REQUIRED_ARGS: dict[str, dict[str, Any]] = {
    "dfm2.monitor.detector.DetectorConfig": {"threshold": 0.1},
    "dfm2.reasoning.vlm_config.VlmConfig": {"model": "some-model", "api_key_env": "SOME_KEY"},
}

# (class, field, value) where that non-finite value is meaningful, with the reason.
MEANINGFUL_NONFINITE: dict[tuple[str, str, float], str] = {
    (
        "dfm2.planning.trajectory_library.TrajectoryLibraryConfig",
        "keep_out_cost",
        math.inf,
    ): "inf: only an infinite (keep-out) sample cost drops a committed plan (documented)",
    (
        "dfm2.agent.stage_configs.TransferConfig",
        "max_voxel_weight",
        math.inf,
    ): "inf: a partial view is weighted up to the whole cause, uncapped (documented)",
}

NONFINITE = (math.nan, math.inf, -math.inf)


def _config_classes() -> dict[str, type]:
    found: dict[str, type] = {}
    for info in pkgutil.walk_packages(dfm2.__path__, "dfm2."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if (
                isinstance(obj, type)
                and dataclasses.is_dataclass(obj)
                and obj.__module__ == module.__name__
                and not name.startswith("_")
                and name.endswith(("Config", "Options"))
            ):
                found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return found


def _has_float(hint: Any) -> bool:
    """Whether a field annotation holds a float somewhere (float, float | None,
    tuple[float, float], tuple[tuple[float, float], ...])."""
    if hint is float:
        return True
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        return any(_has_float(a) for a in typing.get_args(hint))
    if typing.get_origin(hint) is tuple:
        return any(_has_float(a) for a in typing.get_args(hint) if a is not Ellipsis)
    return False


def _float_leaves(value: Any, path: tuple[int, ...] = ()) -> Iterator[tuple[int, ...]]:
    """Positions of the numbers inside a (nested) tuple value; () for a bare number."""
    if isinstance(value, tuple):
        for i, item in enumerate(value):
            yield from _float_leaves(item, (*path, i))
    elif (isinstance(value, int | float) and not isinstance(value, bool)) or value is None:
        yield path


def _replaced(value: Any, path: tuple[int, ...], new: float) -> Any:
    if not path:
        return new
    items = list(value)
    items[path[0]] = _replaced(items[path[0]], path[1:], new)
    return tuple(items)


def _cases() -> list[Any]:
    cases = []
    for key, cls in sorted(_config_classes().items()):
        hints = typing.get_type_hints(cls)
        names = [f.name for f in dataclasses.fields(cls) if f.init and _has_float(hints[f.name])]
        base = cls(**REQUIRED_ARGS.get(key, {})) if names else None
        for name in names:
            default = getattr(base, name)
            for path in _float_leaves(default):
                label = f"{key.removeprefix('dfm2.')}.{name}{list(path) or ''}"
                cases.append(pytest.param(cls, key, name, path, id=label))
    return cases


CASES = _cases()


def test_discovery_finds_the_configs() -> None:
    """The walk sees the configs of every layer (not an empty parametrisation)."""
    found = _config_classes()
    for key in (
        "dfm2.disturbance.config.KernelFieldConfig",
        "dfm2.monitor.calibration.CalibrationConfig",
        "dfm2.agent.stage_configs.FitConfig",
        "dfm2.sim.drone.warehouse.WarehouseConfig",
        "dfm2.eval.characterise.synthetic.SyntheticFanConfig",
        *REQUIRED_ARGS,
    ):
        assert key in found
    assert len(CASES) > 250


@pytest.mark.parametrize(("cls", "key", "name", "path"), CASES)
def test_nonfinite_float_field_is_refused_by_name(
    cls: type, key: str, name: str, path: tuple[int, ...]
) -> None:
    base = cls(**REQUIRED_ARGS.get(key, {}))
    for bad in NONFINITE:
        if (key, name, bad) in MEANINGFUL_NONFINITE:
            continue
        value = _replaced(getattr(base, name), path, bad)
        with pytest.raises(ValueError) as info:
            dataclasses.replace(base, **{name: value})
        assert name in str(info.value), f"{name}={bad}: {info.value}"


@pytest.mark.parametrize(("key", "name", "value"), list(MEANINGFUL_NONFINITE))
def test_documented_nonfinite_values_are_accepted(key: str, name: str, value: float) -> None:
    cls = _config_classes()[key]
    base = cls(**REQUIRED_ARGS.get(key, {}))
    assert getattr(dataclasses.replace(base, **{name: value}), name) == value
