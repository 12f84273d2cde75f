"""House rules of DESIGN.md that code review alone would miss.

The rule table comes first; edit it as the tree moves. The machinery (what counts
as an import, how ``from pkg import name`` and ``TYPE_CHECKING`` are read, how
cycles are found) is in ``tests/architecture_rules.py``, and the planted-tree tests
at the bottom prove it catches each kind of violation.
"""

from __future__ import annotations

import functools
import textwrap
from pathlib import Path

import pytest

from architecture_rules import (
    Import,
    Tree,
    collect_imports,
    describe_cycle,
    find_cycles,
    forbidden_imports,
    formatting_escapes,
    import_graph,
    library_imports,
    long_modules,
    scan_tree,
    truth_reads,
    unlisted_imports,
)

SRC = Path(__file__).resolve().parents[1] / "src" / "dfm2"

# ── rule table ──────────────────────────────────────────────────────────────────────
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
UPSTREAM = ("dfm2.sim", "dfm2.eval", "dfm2.cli")

# Simulator truth a robot does not have: per-pixel instance ids and their names. Only
# the simulator (which makes it and models perception on it) and the evaluation (which
# scores against it) may touch these names; the agent gets what a robot's camera gives.
TRUTH_ATTRIBUTES = ("labels", "label_names", "scene_truth")
TRUTH_SYMBOLS = ("SceneTruth", "instance_image")
TRUTH_ALLOWED = ("dfm2.sim", "dfm2.eval")

# Libraries that write or read a run's recordings (rerun's .rrd, ROS bags) are the
# evaluation's business: the robot's own packages never import them.
RECORDING_LIBRARIES = ("rerun", "rosbags")
RECORDING_ALLOWED = ("dfm2.eval",)

# (source package or module, what neither it nor anything under it may import).
# Every kind of import counts here, TYPE_CHECKING-only ones and module-name strings too.
FORBIDDEN: tuple[tuple[str, tuple[str, ...]], ...] = (
    *((f"dfm2.{p}", UPSTREAM) for p in ALGORITHM_PACKAGES),
    ("dfm2.sim.core", ("dfm2.sim.drone", "dfm2.sim.ground")),
    ("dfm2.sim.drone", ("dfm2.sim.ground",)),
    ("dfm2.sim.ground", ("dfm2.sim.drone",)),
    (
        "dfm2.eval.common",
        (
            "dfm2.eval.warehouse",
            "dfm2.eval.corridor",
            "dfm2.eval.attribution",
            "dfm2.eval.characterise",
        ),
    ),
    ("dfm2.eval.warehouse", ("dfm2.eval.corridor",)),
    ("dfm2.eval.corridor", ("dfm2.eval.warehouse",)),
)
# (source, the only modules of dfm2 it may import besides itself). The typed messages
# and the argument checks sit under everything; Frame lives in monitor.buffer and is
# re-exported by types, so buffer is held to the same rule and the three stay closed.
ONLY: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("dfm2.types", ("dfm2._checks", "dfm2.monitor.buffer")),
    ("dfm2._checks", ("dfm2.types",)),
    ("dfm2.monitor.buffer", ("dfm2.types", "dfm2._checks")),
)
# Sub-packages of the restructuring: a rule whose source is one of these and does not
# exist yet is skipped with a reason; a rule whose source is neither here nor in the
# tree fails (a typo must not skip forever).
PLANNED = (
    "dfm2.sim.core",
    "dfm2.sim.drone",
    "dfm2.sim.ground",
    "dfm2.eval.common",
    "dfm2.eval.warehouse",
    "dfm2.eval.corridor",
    "dfm2.eval.attribution",
    "dfm2.eval.characterise",
    "dfm2.agent.ground",
)
MAX_MODULE_LINES = 450
# ────────────────────────────────────────────────────────────────────────────────────


@functools.cache
def _real() -> tuple[Tree, tuple[Import, ...]]:
    tree = scan_tree(SRC)
    imports, problems = collect_imports(tree)
    assert not problems, f"imports the checker cannot resolve: {problems}"
    return tree, tuple(imports)


def _require(tree: Tree, source: str) -> None:
    if tree.exists(source):
        return
    if source in PLANNED:
        pytest.skip(f"{source} does not exist yet (planned)")
    pytest.fail(f"rule source {source} is neither in the tree nor in PLANNED")


def _listing(found: list[Import]) -> str:
    return "\n  ".join(str(i) for i in sorted(found, key=lambda i: (i.importer, i.line)))


@pytest.mark.parametrize(("source", "forbidden"), FORBIDDEN, ids=[s for s, _ in FORBIDDEN])
def test_layer_rules(source: str, forbidden: tuple[str, ...]) -> None:
    tree, imports = _real()
    _require(tree, source)
    bad = forbidden_imports(imports, source, forbidden)
    assert not bad, f"{source} may not import {forbidden} (data flows down):\n  {_listing(bad)}"


@pytest.mark.parametrize(("source", "allowed"), ONLY, ids=[s for s, _ in ONLY])
def test_foundation_modules_import_only_each_other(source: str, allowed: tuple[str, ...]) -> None:
    tree, imports = _real()
    _require(tree, source)
    bad = unlisted_imports(imports, source, allowed)
    assert not bad, f"{source} may import only {allowed} of dfm2:\n  {_listing(bad)}"


def test_no_import_cycles_between_files() -> None:
    tree, imports = _real()
    graph = import_graph(tree, imports)
    cycles = find_cycles(graph)
    chains = "\n  ".join(describe_cycle(graph, c) for c in cycles)
    assert not cycles, f"{len(cycles)} import cycles (module:line of each import):\n  {chains}"


def test_formatting_is_never_switched_off() -> None:
    hits = formatting_escapes(SRC)
    assert not hits, (
        f"{len(hits)} formatter escapes (split the module along a seam instead):\n  "
        + "\n  ".join(hits)
    )


def test_modules_stay_small() -> None:
    too_long = long_modules(SRC, MAX_MODULE_LINES)
    assert not too_long, f"modules over {MAX_MODULE_LINES} lines: {too_long}"


def test_simulator_truth_stays_in_sim_and_eval() -> None:
    tree, _ = _real()
    hits = truth_reads(tree, TRUTH_ATTRIBUTES, TRUTH_SYMBOLS, TRUTH_ALLOWED)
    assert not hits, "simulator truth read outside dfm2.sim / dfm2.eval:\n" + "\n".join(hits)


def test_recording_libraries_stay_in_eval() -> None:
    tree, _ = _real()
    hits = library_imports(tree, RECORDING_LIBRARIES, RECORDING_ALLOWED)
    assert not hits, f"{RECORDING_LIBRARIES} imported outside dfm2.eval:\n" + "\n".join(hits)


def test_collector_sees_the_real_tree() -> None:
    tree, imports = _real()
    assert len(tree.modules) > 50
    seen = {(i.importer, i.name) for i in imports}
    assert ("dfm2.types", "dfm2.monitor.buffer.Frame") in seen


# ── planted trees: the checker must catch each kind of violation ────────────────────
def _plant(tmp_path: Path, files: dict[str, str]) -> Tree:
    """Write ``files`` (path under dfm2/ → source) with an empty ``__init__.py`` in every
    folder that lacks one, and scan the tree."""
    root = tmp_path / "dfm2"
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text).lstrip())
    for folder in [root, *(p for p in root.rglob("*") if p.is_dir())]:
        (folder / "__init__.py").touch()
    return scan_tree(root)


def _imports(tree: Tree) -> list[Import]:
    imports, problems = collect_imports(tree)
    assert not problems
    return imports


def _bad(imports: list[Import], source: str, forbidden: tuple[str, ...]) -> set[tuple[str, str]]:
    return {(i.importer, i.name) for i in forbidden_imports(imports, source, forbidden)}


def test_planted_layer_violations_are_each_reported(tmp_path: Path) -> None:
    tree = _plant(
        tmp_path,
        {
            "sim/world.py": "class World: ...\n",
            "sim/cli.py": "",
            "eval/bench.py": "",
            "cli.py": "",
            "planning/rel.py": "from .. import sim\n",
            "planning/rel2.py": "from ..sim.world import World\n",
            "planning/top.py": "from dfm2 import eval\n",
            "planning/plain.py": "import dfm2.cli as c\nimport dfm2.sim.world\n",
            "planning/lazy.py": """
                import importlib
                from importlib import import_module as load

                def f():
                    return importlib.import_module("dfm2.sim.world")

                def g():
                    return load("..sim", package=__package__)

                def h(name):
                    return importlib.import_module(f"dfm2.eval.{name}")
            """,
            "planning/dunder.py": "M = __import__('dfm2.eval.bench')\n",
            "planning/typed.py": """
                from typing import TYPE_CHECKING

                if TYPE_CHECKING:
                    from dfm2.sim.world import World
            """,
            "planning/guarded.py": """
                try:
                    from dfm2.eval import bench
                except ImportError:
                    bench = None
            """,
            "planning/registry.py": 'GROUPS = (("dfm2.sim.cli", "register"),)\n',
            "planning/clean.py": """
                import numpy
                from dfm2.planning import rel

                NOTE = "see dfm2.sim.world"  # prose, not a bare module name
            """,
        },
    )
    imports = _imports(tree)
    bad = _bad(imports, "dfm2.planning", UPSTREAM)
    assert bad == {
        ("dfm2.planning.rel", "dfm2.sim"),
        ("dfm2.planning.rel2", "dfm2.sim.world.World"),
        ("dfm2.planning.top", "dfm2.eval"),
        ("dfm2.planning.plain", "dfm2.cli"),
        ("dfm2.planning.plain", "dfm2.sim.world"),
        ("dfm2.planning.lazy", "dfm2.sim.world"),
        ("dfm2.planning.lazy", "dfm2.sim"),
        ("dfm2.planning.lazy", "dfm2.eval"),
        ("dfm2.planning.dunder", "dfm2.eval.bench"),
        ("dfm2.planning.typed", "dfm2.sim.world.World"),
        ("dfm2.planning.guarded", "dfm2.eval.bench"),
        ("dfm2.planning.registry", "dfm2.sim.cli"),
    }
    by_name = {(i.importer, i.name): i for i in imports}
    assert by_name["dfm2.planning.rel", "dfm2.sim"].target == "dfm2.sim"  # a package, not dfm2
    assert by_name["dfm2.planning.top", "dfm2.eval"].target == "dfm2.eval"
    assert by_name["dfm2.planning.rel2", "dfm2.sim.world.World"].target == "dfm2.sim.world"
    assert by_name["dfm2.planning.lazy", "dfm2.sim.world"].lazy
    assert not by_name["dfm2.planning.typed", "dfm2.sim.world.World"].runtime
    assert not by_name["dfm2.planning.registry", "dfm2.sim.cli"].runtime


def test_planted_subpackage_rules(tmp_path: Path) -> None:
    tree = _plant(
        tmp_path,
        {
            "sim/__init__.py": "from .core.geometry import BoxSet\n",
            "sim/core/geometry.py": "class BoxSet: ...\n",
            "sim/core/bad.py": "from ..drone import quad\n",
            "sim/drone/quad.py": "from ..core.geometry import BoxSet\n",
            "sim/drone/__init__.py": "from . import quad\n",
            "sim/ground/robot.py": "def f():\n    from dfm2.sim.drone.quad import x\n",
            "eval/common/runner.py": """
                import importlib
                importlib.import_module(".x", "dfm2.eval.corridor")
            """,
            "eval/corridor/x.py": "",
            "types.py": "from dfm2._checks import check\nfrom dfm2.planning import base\n",
            "_checks.py": "def check(): ...\n",
            "planning/base.py": "",
        },
    )
    imports = _imports(tree)
    names = {(i.importer, i.name) for i in imports}
    assert ("dfm2.sim", "dfm2.sim.core.geometry.BoxSet") in names  # __init__ is its package
    assert ("dfm2.sim.drone.quad", "dfm2.sim.core.geometry.BoxSet") in names
    assert ("dfm2.sim.drone", "dfm2.sim.drone.quad") in names
    core = ("dfm2.sim.drone", "dfm2.sim.ground")
    assert _bad(imports, "dfm2.sim.core", core) == {("dfm2.sim.core.bad", "dfm2.sim.drone.quad")}
    assert _bad(imports, "dfm2.sim.ground", ("dfm2.sim.drone",)) == {
        ("dfm2.sim.ground.robot", "dfm2.sim.drone.quad.x")
    }
    assert _bad(imports, "dfm2.sim.drone", ("dfm2.sim.ground",)) == set()
    assert _bad(imports, "dfm2.eval.common", ("dfm2.eval.corridor",)) == {
        ("dfm2.eval.common.runner", "dfm2.eval.corridor.x")
    }
    only = {
        (i.importer, i.name) for i in unlisted_imports(imports, "dfm2.types", ("dfm2._checks",))
    }
    assert only == {("dfm2.types", "dfm2.planning.base")}


def test_planted_cycles_are_reported_as_chains(tmp_path: Path) -> None:
    tree = _plant(
        tmp_path,
        {
            # two files, closed by a lazy import
            "sim/a.py": "from dfm2.eval import b\n",
            "eval/b.py": "def f():\n    from dfm2.sim.a import X\n",
            # three files
            "eval/c1.py": "from dfm2.eval.c2 import Y\n",
            "eval/c2.py": "import dfm2.eval.c3\n",
            "eval/c3.py": "import importlib\nimportlib.import_module('dfm2.eval.c1')\n",
            # a submodule reading a name through its package, which re-exports it
            "mapping/__init__.py": "from dfm2.mapping.grid import Grid\n",
            "mapping/grid.py": "from dfm2.mapping import VOXEL\n",
            # importing lib.m runs lib/__init__, which imports lib.w, which imports the importer
            "agent/x.py": "from dfm2.library.m import M\n",
            "library/__init__.py": "from dfm2.library.w import W\n",
            "library/m.py": "",
            "library/w.py": "from dfm2.agent.x import X\n",
        },
    )
    graph = import_graph(tree, _imports(tree))
    assert find_cycles(graph) == [
        ("dfm2.eval.b", "dfm2.sim.a"),
        ("dfm2.mapping", "dfm2.mapping.grid"),
        ("dfm2.agent.x", "dfm2.library", "dfm2.library.w"),
        ("dfm2.eval.c1", "dfm2.eval.c2", "dfm2.eval.c3"),
    ]
    text = describe_cycle(graph, ("dfm2.eval.b", "dfm2.sim.a"))
    assert text == "dfm2.eval.b:2 (lazy) → dfm2.sim.a:1 → dfm2.eval.b"
    assert "__init__ of dfm2.library" in describe_cycle(
        graph, ("dfm2.agent.x", "dfm2.library", "dfm2.library.w")
    )


def test_planted_formatter_escapes_are_reported(tmp_path: Path) -> None:
    tree = _plant(
        tmp_path,
        {
            "planning/x.py": "a = [1,2]  # fmt: skip\nb = '# fmt: skip in a string'\n",
            "mapping/y.py": "x = 1\n# fmt: off\ny = [ 1 ]\n# fmt: on\n",
            "library/z.py": "x = 1  # noqa: E501  # yapf: disable\n",
        },
    )
    assert formatting_escapes(tree.root) == [
        "dfm2/library/z.py:1",
        "dfm2/mapping/y.py:2",
        "dfm2/planning/x.py:1",
    ]
    assert long_modules(tree.root, 1) == {"dfm2/mapping/y.py": 4, "dfm2/planning/x.py": 2}


def test_a_clean_planted_tree_reports_nothing(tmp_path: Path) -> None:
    tree = _plant(
        tmp_path,
        {
            "types.py": "from dfm2._checks import check\n",
            "_checks.py": "def check(): ...\n",
            # re-exports, siblings through module paths or submodule names: no cycle
            "planning/__init__.py": "from dfm2.planning.base import Planner\nfrom . import costs\n",
            "planning/base.py": """
                from typing import TYPE_CHECKING

                from dfm2.planning import costs
                from dfm2.planning.costs import cost
                from dfm2.types import State

                if TYPE_CHECKING:
                    from dfm2.planning.dwa import Dwa
            """,
            "planning/costs.py": "import numpy as np\nfrom dfm2 import types\n",
            "planning/dwa.py": "from .base import Planner\n",
            # sim and eval import down the table, lazily or not
            "sim/world.py": "from dfm2.planning import Planner\n",
            "eval/bench.py": """
                from dfm2.sim.world import World

                def f():
                    import dfm2.planning
            """,
            "cli.py": "GROUPS = (('dfm2.eval.bench', 'register'),)\n",
        },
    )
    imports = _imports(tree)
    assert imports  # it did read them
    for source, forbidden in FORBIDDEN:
        assert not forbidden_imports(imports, source, forbidden), source
    for source, allowed in ONLY:
        assert not unlisted_imports(imports, source, allowed), source
    assert find_cycles(import_graph(tree, imports)) == []
    assert formatting_escapes(tree.root) == []


def test_planted_truth_reads_are_each_reported(tmp_path: Path) -> None:
    tree = _plant(
        tmp_path,
        {
            "agent/peek.py": """
                def names(frame, mission):
                    ids = frame.labels
                    return mission.label_names, ids
            """,
            "reasoning/kw.py": """
                def ask(make):
                    return make(label_names={1: "fan"})
            """,
            "planning/dyn.py": """
                def truth(world):
                    return getattr(world, "scene_truth")
            """,
            "library/typed.py": """
                from dfm2.sim.core.truth import SceneTruth
            """,
            "sim/ok.py": """
                def fine(world):
                    return world.scene_truth.labels_at(0.0), world.label_names
            """,
            "eval/ok.py": """
                def score(frame_truth):
                    return frame_truth.labels
            """,
            "mapping/clean.py": """
                def voxel_labels(grid):
                    labels = grid.names
                    return labels
            """,
        },
    )
    hits = truth_reads(tree, TRUTH_ATTRIBUTES, TRUTH_SYMBOLS, ("dfm2.sim", "dfm2.eval"))
    assert hits == [
        "dfm2/agent/peek.py:2 .labels",
        "dfm2/agent/peek.py:3 .label_names",
        "dfm2/library/typed.py:1 SceneTruth",
        "dfm2/planning/dyn.py:2 'scene_truth'",
        "dfm2/reasoning/kw.py:2 label_names=",
    ]


def test_planted_recording_library_imports_are_each_reported(tmp_path: Path) -> None:
    tree = _plant(
        tmp_path,
        {
            "agent/top.py": "import rerun as rr\n",
            "agent/lazy.py": "def f():\n    from rerun.blueprint import Blueprint\n",
            "mapping/typed.py": """
                from typing import TYPE_CHECKING

                if TYPE_CHECKING:
                    import rosbags.rosbag2
            """,
            "mapping/fine.py": "import rerunx\nfrom . import rerun\n",
            "eval/log.py": "import rerun\n",
        },
    )
    hits = library_imports(tree, RECORDING_LIBRARIES, RECORDING_ALLOWED)
    assert hits == [
        "dfm2/agent/lazy.py:2 rerun.blueprint",
        "dfm2/agent/top.py:1 rerun",
        "dfm2/mapping/typed.py:4 rosbags.rosbag2",
    ]
