"""House rules of DESIGN.md that code review alone would miss."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "dfm2"
ALGORITHM_PACKAGES = (
    "monitor",
    "perception",
    "mapping",
    "reasoning",
    "disturbance",
    "library",
    "planning",
    "agent",
)
FORBIDDEN = ("dfm2.sim", "dfm2.eval", "dfm2.cli")
MAX_MODULE_LINES = 450


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _modules(packages: tuple[str, ...]) -> list[Path]:
    return sorted(p for pkg in packages if (SRC / pkg).is_dir() for p in (SRC / pkg).rglob("*.py"))


@pytest.mark.parametrize("path", _modules(ALGORITHM_PACKAGES), ids=lambda p: p.stem)
def test_algorithm_packages_never_import_sim_eval_or_cli(path: Path) -> None:
    bad = sorted(
        name
        for name in _imports(path)
        if any(name == f or name.startswith(f + ".") for f in FORBIDDEN)
    )
    assert not bad, f"{path.relative_to(SRC)} imports {bad}: data flows sim/eval → algorithms only"


def test_modules_stay_small() -> None:
    too_long = {
        str(p.relative_to(SRC)): n
        for p in SRC.rglob("*.py")
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not too_long, f"modules over {MAX_MODULE_LINES} lines: {too_long}"
