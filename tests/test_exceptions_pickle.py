"""Every exception class dfm2 defines survives pickling (so it crosses the bench's
process pool as itself, with its message), found by reading the source tree: a new
error class is covered without touching this file."""

from __future__ import annotations

import ast
import builtins
import importlib
import inspect
import pickle
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "dfm2"
_BUILTIN_ERRORS = {
    name
    for name, obj in vars(builtins).items()
    if isinstance(obj, type) and issubclass(obj, BaseException)
}


def _base_name(node: ast.expr) -> str:
    return node.attr if isinstance(node, ast.Attribute) else getattr(node, "id", "")


def exception_classes() -> list[tuple[str, str]]:
    """(module, class name) of every class under src/dfm2 that derives, by the names
    of its bases, from an exception: a builtin one, one whose name ends in Error or
    Exception (an imported library's), or another class found here."""
    classes: list[tuple[str, str, list[str]]] = []
    for path in sorted(SRC.rglob("*.py")):
        parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ClassDef):
                classes.append((module, node.name, [_base_name(b) for b in node.bases]))
    found: set[str] = set()
    grew = True
    while grew:  # until no class is added: subclasses of subclasses
        grew = False
        for _, name, bases in classes:
            if name not in found and any(
                b in _BUILTIN_ERRORS or b in found or b.endswith(("Error", "Exception"))
                for b in bases
            ):
                found.add(name)
                grew = True
    return sorted((module, name) for module, name, _ in classes if name in found)


CLASSES = exception_classes()


def test_the_discovery_finds_the_known_error_classes() -> None:
    names = {name for _, name in CLASSES}
    assert {"ScenarioError", "StageError", "BagError", "LibraryCorruptError", "CliError"} <= names
    assert "ScenarioFormat" not in names and "DangerEntry" not in names


def _instance(cls: type[BaseException]) -> BaseException:
    """``cls`` built with a distinct hostile string for each required argument."""
    try:
        signature = list(inspect.signature(cls).parameters.values())
    except ValueError:  # the builtin (*args) constructor of a class without its own
        signature = []
    params = [
        p
        for p in signature
        if p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
    ]
    args = [f"{p.name} [/bold] \x1b[31m ü" for p in params] or ["what [/bold] went wrong"]
    return cls(*args)


@pytest.mark.parametrize(("module", "name"), CLASSES, ids=[n for _, n in CLASSES])
def test_every_exception_class_pickles_with_its_message_and_fields(module, name) -> None:
    cls = getattr(importlib.import_module(module), name)
    assert issubclass(cls, BaseException), f"{module}.{name} is not an exception"
    exc = _instance(cls)
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is cls
    assert str(back) == str(exc) and "[/bold]" in str(back)
    assert back.args == exc.args
    assert vars(back) == vars(exc)  # stage, key_path, source … come back too
