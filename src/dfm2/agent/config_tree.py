"""Nested frozen-dataclass configs: the resolved dict, rebuilding one from a dict, and
overrides by dotted path or by a leaf name that is unique in the tree.

Used by :class:`~dfm2.agent.config.AgentConfig` and the ground agent's config; works
on any tree of frozen dataclasses:

* :func:`config_to_dict` — plain JSON-able values, nested like the dataclasses (tuples
  become lists).
* :func:`config_from_dict` — the same dataclasses back from such a dict, types read from the
  fields' annotations (lists become tuples where the field is a tuple); keys that are
  no field are refused by dotted name, absent keys keep their defaults.
* :func:`check_types` — each named sub-config is an instance of its type (the
  ``__post_init__`` check of a config that holds others).
* :func:`apply_overrides` — a copy with values replaced, each named by a dotted path
  (``"planner.cruise_speed_mps"``) or by its leaf name when only one field of the tree
  has it (``"cruise_speed_mps"``); an ambiguous or unknown name is refused with the
  candidates. A sub-config is replaced by an instance of its type or updated from a
  mapping of its own fields.

A backend selector (a config with ``name`` and ``options``, e.g.
:class:`~dfm2.perception.EncoderConfig`) says which options type a name takes with a
classmethod ``options_type_for(name)``; a new ``name`` without new ``options`` gets the
new backend's defaults.

Errors name the dotted path: a sub-config whose own messages already start with its
section (``_section``, e.g. ``"planner"``) gets the path above it; any other gets the
whole path in front of the field its message names.
"""

from __future__ import annotations

import dataclasses
import difflib
import numbers
import re
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar, Union

T = TypeVar("T")
_FIELD = re.compile(r"^([A-Za-z_]\w*)[.:]")


def check_types(config: Any, kinds: Mapping[str, type], prefix: str = "") -> None:
    """Refuse the first field ``name`` of ``kinds`` whose value is not a ``kinds[name]``:
    ``f"{prefix}{name}: expected a(n) {kind}, got {type}"``."""
    for name, kind in kinds.items():
        value = getattr(config, name)
        if not isinstance(value, kind):
            article = "an" if kind.__name__[:1] in "AEIOU" else "a"
            got = type(value).__name__
            raise ValueError(f"{prefix}{name}: expected {article} {kind.__name__}, got {got}")


def config_to_dict(config: Any) -> dict[str, Any]:
    """The config as nested plain values (see module docstring)."""
    return {f.name: _plain(getattr(config, f.name)) for f in dataclasses.fields(config)}


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return config_to_dict(value)
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, bool | str) or value is None:
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    return repr(value)


def config_from_dict(cls: type[T], data: Any, path: str = "") -> T:
    """A ``cls`` rebuilt from :func:`config_to_dict`'s output (see module docstring)."""
    if not isinstance(data, Mapping):
        raise ValueError(f"{path or cls.__name__}: expected a mapping, got {type(data).__name__}")
    known = [f.name for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(known))
    if unknown:
        where = ", ".join(_join(path, str(k)) for k in unknown)
        raise ValueError(f"{where}: unknown key; {cls.__name__} has {known}")
    hints = _hints(cls)
    kw: dict[str, Any] = {}
    for name in known:
        if name not in data:
            continue
        p = _join(path, name)
        if name == "options" and hasattr(cls, "options_type_for"):
            kw[name] = _options(cls, data, p)
        else:
            kw[name] = _decode(hints.get(name, Any), data[name], p)
    return _construct(cls, path, lambda: cls(**kw))


def _options(cls: Any, data: Mapping[str, Any], path: str) -> Any:
    value = data["options"]
    if value is None:
        return None
    name = data.get("name", _default(cls, "name"))
    kind = cls.options_type_for(name)
    if kind is None:
        raise ValueError(f"{path}: {name!r} takes no options (none registered), got {value!r}")
    return config_from_dict(kind, value, path)


def _default(cls: Any, name: str) -> Any:
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return f.default


def _hints(cls: type) -> dict[str, Any]:
    try:
        return typing.get_type_hints(cls)
    except Exception:  # an annotation that cannot be resolved: values go in as given
        return {}


def _decode(tp: Any, value: Any, path: str) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Union or origin is types.UnionType:
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return _decode(rest[0], value, path)
        classes = [a for a in rest if dataclasses.is_dataclass(a)]
        if isinstance(value, Mapping) and len(classes) == 1:
            return config_from_dict(classes[0], value, path)
        return value
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return None if value is None else config_from_dict(tp, value, path)
    if origin is tuple and isinstance(value, list | tuple):
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_decode(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if args and len(args) == len(value):
            pairs = enumerate(zip(args, value, strict=True))
            return tuple(_decode(a, v, f"{path}[{i}]") for i, (a, v) in pairs)
        return tuple(value)
    return value


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def _construct(cls: Any, path: str, make: Any) -> Any:
    """``make()``, its ValueError re-raised with ``path`` in front (module docstring)."""
    try:
        return make()
    except ValueError as exc:
        raise ValueError(_prefixed(cls, path, str(exc))) from exc


def _prefixed(cls: Any, path: str, message: str) -> str:
    if not path:
        return message
    section = getattr(cls, "_section", None)
    if section and message.startswith(f"{section}.") and path.endswith(section):
        return path[: -len(section)] + message
    m = _FIELD.match(message)
    names = {f.name for f in dataclasses.fields(cls)}
    if m and m.group(1) in names:
        return f"{path}.{message}"
    return f"{path}: {message}"


# ------------------------------------------------------------------ overrides
def paths(config: Any, prefix: str = "") -> list[str]:
    """Every dotted path of the tree, sub-configs and leaves, depth first."""
    out = []
    for f in dataclasses.fields(config):
        p = _join(prefix, f.name)
        out.append(p)
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            out.extend(paths(value, p))
    return out


def resolve(
    config: Any, key: str, aliases: Mapping[str, str] | None = None, where: str = "overrides"
) -> str:
    """The dotted path ``key`` names: itself, an alias, or the one path ending in it."""
    if not isinstance(key, str) or not key:
        raise ValueError(f"{where}: names must be non-empty strings, got {key!r}")
    if aliases and key in aliases:
        return aliases[key]
    every = paths(config)
    kind = type(config).__name__
    if "." in key:
        if key in every:
            return key
        close = difflib.get_close_matches(key, every, n=3)
        raise ValueError(f"{where}: unknown {kind} path {key!r}; close: {close}")
    found = [p for p in every if p.rsplit(".", 1)[-1] == key]
    if len(found) == 1:
        return found[0]
    if found:
        raise ValueError(f"{where}: {key!r} is ambiguous in {kind}; give one of {found}")
    leaves = sorted({p.rsplit(".", 1)[-1] for p in every} | set(aliases or ()))
    close = difflib.get_close_matches(key, leaves, n=3)
    raise ValueError(f"{where}: unknown {kind} field {key!r}; close: {close}")


def apply_overrides(
    config: T,
    overrides: Mapping[str, Any],
    aliases: Mapping[str, str] | None = None,
    where: str = "overrides",
) -> T:
    """A copy of ``config`` with ``overrides`` (dotted paths or unique leaf names).

    A backend's new ``name`` is applied first, so the same call may set fields of
    the new backend's options (``{"encoder.name": "x", "encoder.options.gain": 2}``)."""
    first: dict[str, Any] = {}
    for key, value in overrides.items():
        try:
            parts = resolve(config, key, aliases, where).split(".")
        except ValueError:
            continue
        parent = _node(config, parts[:-1])
        if parts[-1] == "name" and hasattr(type(parent), "options_type_for"):
            first[key] = value
    if first:
        config = _apply_named(config, first, aliases, where)
    rest = {k: v for k, v in overrides.items() if k not in first}
    return _apply_named(config, rest, aliases, where)


def _node(config: Any, parts: list[str]) -> Any:
    for name in parts:
        config = getattr(config, name)
    return config


def _apply_named(
    config: T, overrides: Mapping[str, Any], aliases: Mapping[str, str] | None, where: str
) -> T:
    changes: dict[tuple[str, ...], Any] = {}
    named: dict[tuple[str, ...], str] = {}
    for key, value in overrides.items():
        parts = tuple(resolve(config, key, aliases, where).split("."))
        if parts in changes:
            raise ValueError(f"{where}: {key!r} and {named[parts]!r} both set {'.'.join(parts)}")
        changes[parts], named[parts] = value, key
    return _apply(config, changes, "")


def _apply(obj: Any, changes: Mapping[tuple[str, ...], Any], path: str) -> Any:
    direct: dict[str, Any] = {}
    nested: dict[str, dict[tuple[str, ...], Any]] = {}
    for parts, value in changes.items():
        if len(parts) == 1:
            direct[parts[0]] = value
        else:
            nested.setdefault(parts[0], {})[parts[1:]] = value
    known = {f.name for f in dataclasses.fields(obj)}
    for name in sorted((set(direct) | set(nested)) - known):
        kind = type(obj).__name__
        raise ValueError(f"{_join(path, name)}: unknown key; {kind} has {sorted(known)}")
    kw: dict[str, Any] = {}
    for name, value in direct.items():
        current = getattr(obj, name)
        if dataclasses.is_dataclass(current) and isinstance(value, Mapping):
            sub = {tuple(str(k).split(".")): v for k, v in value.items()}
            value = _apply(current, sub, _join(path, name))
        kw[name] = value
    for name, sub in nested.items():
        base = kw.get(name, getattr(obj, name))
        p = _join(path, name)
        if not dataclasses.is_dataclass(base):
            raise ValueError(f"{p}: is a {type(base).__name__}, it has no fields to set")
        kw[name] = _apply(base, sub, p)
    backend = hasattr(type(obj), "options_type_for") and "options" not in kw
    if backend and "name" in kw and kw["name"] != obj.name:
        kw["options"] = None  # the new backend's defaults
    return _construct(type(obj), path, lambda: dataclasses.replace(obj, **kw))
