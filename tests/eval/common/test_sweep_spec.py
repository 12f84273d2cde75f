"""Sweep files: cells of grids and lists, their names, identities and resolved
configs; every malformed file refused naming the file and the key (nothing runs)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from dfm2.agent import method_config
from dfm2.eval.common.sweep_spec import identity, read_sweep
from dfm2.eval.sweep_cli import sweep_targets

REPO = Path(__file__).resolve().parents[3]
TINY = REPO / "sweeps" / "corridor-tiny.toml"


def _read(path: Path, **run):
    return read_sweep(path, sweep_targets(), **{"workers": 1, **run})


def _file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_a_grid_makes_every_combination_with_its_resolved_configs() -> None:
    sweep = _read(TINY)
    assert sweep.suite == "corridor"
    assert sweep.swept == ("agent.hazard_weight", "bench.first_seed")
    names = [c.name.rsplit("-", 1)[0] for c in sweep.cells]
    assert names == [
        "hazard_weight=0.3,first_seed=201",
        "hazard_weight=0.3,first_seed=202",
        "hazard_weight=0.6,first_seed=201",
        "hazard_weight=0.6,first_seed=202",
    ]
    cell = sweep.cells[2]
    assert cell.config.first_seed == 201 and cell.config.trials == 1
    assert cell.config.methods == ("dwa", "dwa+dfm2")
    assert cell.config.world == {
        "n_legs": (2, 2),
        "leg_length_m": (3.0, 3.0),
        "objects_per_leg": (1, 1),
    }
    assert cell.run_config.agents["dwa+dfm2"]["hazard_weight"] == 0.6
    assert cell.run_config.settings["world"]["n_legs"] == [2, 2]
    assert cell.columns["dwa"] == {"agent.hazard_weight": 0.6, "bench.first_seed": 201}
    assert cell.sets == ("agent.hazard_weight", "bench.first_seed")


def test_a_cells_identity_is_what_it_runs_not_how() -> None:
    here = _read(TINY)
    there = _read(TINY, workers=2, executor="ray", address="auto")
    assert [c.name for c in here.cells] == [c.name for c in there.cells]
    assert len({c.name for c in here.cells}) == 4
    assert there.cells[0].config.executor == "ray" and there.cells[0].config.address == "auto"
    assert identity("corridor", here.cells[0].run_config) != identity(
        "warehouse", here.cells[0].run_config
    )


def test_grids_that_share_a_cell_run_it_once_like_tune_grid(tmp_path: Path) -> None:
    path = _file(
        tmp_path,
        """
        [bench]
        trials = 2
        split = "tune"
        first_seed = 201
        [[grid]]
        "bench.methods" = ["droan-gl"]
        [[grid]]
        "bench.methods" = ["pro-active"]
        "agent.hazard.gaussian_sigma_per_clearance" = [0.25, 0.5]
        [[grid]]
        "bench.methods" = ["pro-active"]
        "agent.hazard.gaussian_weight" = [1.0, 2.0]
        """,
    )
    sweep = _read(path)
    # pro-active's defaults are σ 0.5 × clearance and weight 2.0: one cell for both grids
    assert len(sweep.cells) == 4
    shared = [c for c in sweep.cells if len(c.sets) == 3]
    assert len(shared) == 1
    assert shared[0].sets == (
        "bench.methods",
        "agent.hazard.gaussian_sigma_per_clearance",
        "agent.hazard.gaussian_weight",
    )
    assert shared[0].columns["pro-active"]["agent.hazard.gaussian_weight"] == 2.0
    assert sweep.cells[0].config.methods == ("droan-gl",)


def test_cells_listed_one_by_one_and_unquoted_dotted_keys(tmp_path: Path) -> None:
    path = _file(
        tmp_path,
        """
        suite = "corridor"
        [bench]
        split = "tune"
        trials = 1
        [[cells]]
        bench.methods = "dwa"
        [[cells]]
        bench.methods = ["dwa+dfm2"]
        agent.stages.hazard.kappa = 3.0
        """,
    )
    sweep = _read(path)
    assert [c.config.methods for c in sweep.cells] == [("dwa",), ("dwa+dfm2",)]
    assert sweep.cells[1].run_config.agents["dwa+dfm2"]["stages"]["hazard"]["kappa"] == 3.0
    assert sweep.cells[1].columns["dwa+dfm2"]["agent.stages.hazard.kappa"] == 3.0


GRID = '[bench]\nsplit = "tune"\ntrials = 1\n[grid]\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("grids = 1\n" + GRID + '"bench.trials" = [1]', r"grids: unknown key; a sweep file has"),
        ('suite = "boat"\n' + GRID + '"bench.trials" = [1]', r"suite: one of \['corridor'"),
        ("max_cells = 0\n" + GRID + '"bench.first_seed" = [1]', r"max_cells: must be an integer"),
        ("[bench]\ntrials = 1\n", r"grid: no cells; give a \[grid\]"),
        (GRID, r"grid: empty; give fields with lists of values"),
        (GRID + '"bench.first_seed" = []', r"grid\.'bench\.first_seed': needs a non-empty list"),
        (GRID + '"bench.first_seed" = 3', r"grid\.'bench\.first_seed': needs .* got 3"),
        (GRID + '"bench.first_seed" = [3, 3]', r"grid\.'bench\.first_seed': 3 is given twice"),
        (GRID + '"bench.trails" = [1]', r"grid\.'bench\.trails': not a bench setting a sweep"),
        (GRID + '"bench.workers" = [1]', r"grid\.'bench\.workers': not a bench setting"),
        (GRID + '"kappa" = [1.0]', r"grid\.'kappa': name a field as bench\.<field>"),
        (GRID + '"agent.hazard.kapa" = [1.0]', r"grid\.'agent\.hazard\.kapa': unknown .*kappa"),
        (GRID + '"agent.hazard.kappa" = ["high"]', r"'agent\.hazard\.kappa': expected float"),
        (GRID + '"bench.first_seed" = ["one"]', r"'bench\.first_seed': expected int \| None"),
        (GRID + '"world.aisles" = [3]', r"grid\.'world\.aisles': not a field of Warehouse"),
        (GRID + '"world.camera" = [{}]', r"grid\.'world\.camera': not a field of Warehouse"),
        (GRID + '"world.hazards_per_aisle" = [[1]]', r"expected tuple\[int, int\], got \[1\]"),
        (GRID + '"bench.trials" = [2]', r"grid\.'bench\.trials': also set in \[bench\]"),
        (GRID + '"bench.methods" = ["nope"]', r"cell methods=nope: bench\.methods: unknown"),
        (GRID + '"bench.library_mode" = ["keep"]', r"cell library_mode=keep: library_mode: "),
        (GRID + '"world.hazards_per_aisle" = [[0, 1]]', r"world\.hazards_per_aisle: need 1"),
        ('[bench]\nsplit = "tune"\n[[cells]]\n', r"cells\[0\]: empty"),
        (
            "[grid]\n" + '"bench.first_seed" = ' + str(list(range(1, 202))),
            r"grid: 201 cells, more than max_cells = 200 \(default MAX_CELLS = 200\)",
        ),
        (
            "max_cells = 3\n" + GRID + '"bench.first_seed" = [1, 2]\n'
            '"bench.library_mode" = ["fresh", "carry"]',
            r"grid: 4 cells, more than max_cells = 3 \(default MAX_CELLS = 200\); set max_cells",
        ),
        ("[grid\n", r"not valid TOML"),
    ],
)
def test_malformed_sweep_files_are_refused_naming_file_and_key(
    tmp_path: Path, text: str, message: str
) -> None:
    path = _file(tmp_path, text)
    with pytest.raises(ValueError, match=f"^{path}: .*{message}"):
        _read(path)


def test_a_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"nope\.toml: cannot read"):
        _read(tmp_path / "nope.toml")


def test_the_tune_grid_sweep_file_is_benchmarks_tune_grid() -> None:
    """sweeps/tune-grid.toml flies exactly the agents of benchmarks/tune_grid.py."""
    spec = importlib.util.spec_from_file_location("tune_grid", REPO / "benchmarks" / "tune_grid.py")
    tune_grid = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tune_grid)
    sweep = _read(REPO / "sweeps" / "tune-grid.toml")
    flown = sorted(
        json.dumps({"method": m, **a}, sort_keys=True)
        for c in sweep.cells
        for m, a in c.config.agents.items()
    )
    grid = tune_grid.cells()
    expected = [{"method": "droan-gl", **method_config("droan-gl").to_dict()}]
    expected += [{"method": m, **cfg} for m, _f, _v, cfg in grid.values()]
    assert flown == sorted(json.dumps(e, sort_keys=True) for e in expected)
    assert len(sweep.cells) == 1 + len(grid) == 18
    config = sweep.cells[0].config
    assert (config.trials, config.split, config.first_seed) == (10, "tune", tune_grid.FIRST_SEED)
