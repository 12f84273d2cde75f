"""The agent's registries by name — methods, fit targets, hazard terms — and their one rule.

A :class:`Registry` is a ``dict`` from name to plug-in (a config factory, a target
factory, a term class) that knows what it holds, so adding one and looking one up
refuse the same way everywhere:

* :meth:`Registry.add` — the name must be a non-empty string and the value what the
  registry accepts; a registered name is replaced only with ``overwrite=True``.
* :meth:`Registry.lookup` — an unknown name is refused listing the known ones.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypeVar

T = TypeVar("T")


class Registry(dict[str, T]):
    """Plug-ins of one kind by name (module docstring).

    key: the config field that names one (``"method"``, ``"hazard_term"``), leading
    the errors; entries: the built-in ones; kind: what an unknown name is called in its
    error (``"hazard term"``; empty: just the name); arg, expected, accepts: the value's
    argument name in the register function, what it must be and the test of that
    (default: a callable ``factory``); hint: appended to the unknown-name error (how to
    add one).
    """

    def __init__(
        self,
        key: str,
        entries: Mapping[str, T] | None = None,
        *,
        kind: str = "",
        arg: str = "factory",
        expected: str = "callable",
        accepts: Callable[[Any], bool] = callable,
        hint: str = "",
    ) -> None:
        super().__init__(entries or {})
        self.key, self.kind, self.hint = key, kind, hint
        self.arg, self.expected, self.accepts = arg, expected, accepts

    def add(self, name: str, value: T, *, overwrite: bool = False) -> None:
        """Register ``value`` as ``name`` (module docstring)."""
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"name: must be a non-empty string, got {name!r}")
        if not self.accepts(value):
            raise ValueError(f"{self.arg}: must be {self.expected}, got {value!r}")
        if name in self and not overwrite:
            raise ValueError(f"{self.key}: {name!r} is already registered (pass overwrite=True)")
        self[name] = value

    def lookup(self, name: Any, where: str | None = None) -> T:
        """The plug-in registered as ``name``; an error naming ``where`` (default: the
        registry's key) and the known names otherwise."""
        value = self.get(name) if isinstance(name, str) else None
        if value is None:
            what = f"{self.kind} {name!r}" if self.kind else repr(name)
            known = sorted(self)
            raise ValueError(f"{where or self.key}: unknown {what}; known: {known}{self.hint}")
        return value
