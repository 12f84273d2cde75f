"""The fields a sweep file names (:mod:`.sweep_spec`): ``bench.<field>`` (a suite
config setting a sweep may set), ``world.<field>`` (the world generator's config) and
``agent.<path>`` (a dotted path, or a leaf name unique in the agent's config tree),
and what a suite tells a sweep about itself (:class:`SweepTarget`). A value is
checked against its field's type before any cell is built: a TOML value that
cannot be the field's is refused naming the key."""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from typing import Any, Union

from dfm2.agent.config_tree import resolve
from dfm2.eval.common.cli import SuiteCommand, parse_resolution

SHARED_BENCH_FIELDS = (
    "trials",
    "methods",
    "first_seed",
    "split",
    "resolution",
    "camera_backend",
    "scenario_file",
    "calibration_s",
    "library_mode",
    "perception",
)
"""Bench settings every suite's sweeps may set (a suite adds its own)."""
NAMESPACES = ("bench", "world", "agent")


@dataclass(frozen=True)
class SweepTarget:
    """What a sweep needs of one suite. suite: its ``dfm2 bench`` command parts;
    world_type: its world generator's config class; registry_config(method): the
    method's registered agent config (``with_overrides``, ``to_dict``); methods():
    the known method names; bench_fields: its sweepable settings beyond
    :data:`SHARED_BENCH_FIELDS`; success_key: its summary's success rate [%];
    metrics: (summary key, title) of its per-method mean ± std metrics; figure_metrics:
    the summary keys drawn against each swept field."""

    suite: SuiteCommand
    world_type: type
    registry_config: Callable[[str], Any]
    methods: Callable[[], Collection[str]]
    bench_fields: tuple[str, ...] = ()
    success_key: str = "success_pct"
    metrics: tuple[tuple[str, str], ...] = ()
    figure_metrics: tuple[str, ...] = ()

    @property
    def sweepable(self) -> tuple[str, ...]:
        """The bench settings a sweep may set."""
        return (*SHARED_BENCH_FIELDS, *self.bench_fields)


def checked_value(
    target: SweepTarget,
    key: str,
    value: Any,
    where: str,
    fixed: Mapping[str, Any] | None = None,
) -> Any:
    """``value`` for the field ``key`` (``ns.rest``), checked against the field's
    type and normalised (a method name → a 1-tuple of methods, lists → tuples)."""
    ns, _, rest = key.partition(".")
    name = key if where in NAMESPACES else f"{where}.{key!r}"
    if ns not in NAMESPACES or not rest:
        raise ValueError(f"{name}: name a field as bench.<field>, world.<field> or agent.<path>")
    if fixed is not None and key in fixed:
        raise ValueError(f"{name}: also set in [{ns}]; set it in one place")
    if ns == "bench":
        if rest not in target.sweepable:
            raise ValueError(
                f"{name}: not a bench setting a sweep sets; one of {list(target.sweepable)}"
            )
        if rest == "methods" and isinstance(value, str):
            value = (value,)
        if rest == "resolution" and isinstance(value, str):
            value = parse_resolution(value)
        hint = typing.get_type_hints(target.suite.config_type)[rest]
    elif ns == "world":
        hints = typing.get_type_hints(target.world_type)
        if rest not in hints or dataclasses.is_dataclass(hints[rest]):
            settable = [n for n, h in hints.items() if not dataclasses.is_dataclass(h)]
            raise ValueError(
                f"{name}: not a field of {target.world_type.__name__}; one of {settable}"
            )
        hint = hints[rest]
    else:
        hint = _agent_hint(target, rest, name)
    if not _fits(value, hint):
        raise ValueError(f"{name}: expected {_describe(hint)}, got {value!r}")
    return _tuples(value)


def _agent_hint(target: SweepTarget, path: str, name: str) -> Any:
    """The type of agent field ``path`` (resolved in the first known method's tree)."""
    method = sorted(target.methods())[0]
    config = target.registry_config(method)
    try:
        parts = resolve(config, path, where=name).split(".")
    except ValueError as exc:
        raise ValueError(str(exc)) from None
    parent = config
    for part in parts[:-1]:
        parent = getattr(parent, part)
    return typing.get_type_hints(type(parent)).get(parts[-1], Any)


def _fits(value: Any, hint: Any) -> bool:
    """Whether a TOML ``value`` fits the type ``hint`` (unknown kinds of hint: yes; the
    config's own checks decide)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return True
    if origin is Union or origin is types.UnionType:
        return any(_fits(value, a) for a in args)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_fits(v, args[0]) for v in value)
        return len(args) == len(value) and all(
            _fits(v, a) for v, a in zip(value, args, strict=True)
        )
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return isinstance(value, Mapping)
    return True


def _describe(hint: Any) -> str:
    text = hint.__name__ if isinstance(hint, type) else str(hint)
    return text.replace("typing.", "").replace("NoneType", "None")


def _tuples(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return tuple(_tuples(v) for v in value)
    return value
