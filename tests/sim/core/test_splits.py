"""Tune and test splits: disjoint seeds, disjoint natural vocabularies, varied layouts."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import pytest

from dfm2.sim.core.splits import (
    LAST_TUNE_SEED,
    MIN_NAMES_PER_SPLIT,
    SPLITS,
    check_seed_range,
    first_seed,
    parse_vocabulary,
    split_of_seed,
    vocabulary,
)
from dfm2.sim.drone.warehouse import WarehouseConfig, generate
from dfm2.sim.ground.corridor_gen import generate_corridor
from dfm2.sim.perception import appearance_class

STRUCTURE = {"storage rack", "wall", "brick corridor wall"}
TUNE_SEEDS, TEST_SEEDS = (1, 2, 3), (LAST_TUNE_SEED + 1, LAST_TUNE_SEED + 2, LAST_TUNE_SEED + 3)


def _raw() -> dict:
    text = resources.files("dfm2.sim.core").joinpath("data/vocabulary.toml").read_text()
    return tomllib.loads(text)


def test_seed_ranges_are_disjoint_and_the_developed_seeds_are_tune() -> None:
    assert {split_of_seed(s) for s in range(1, 26)} == {"tune"}
    assert split_of_seed(LAST_TUNE_SEED) == "tune"
    assert split_of_seed(LAST_TUNE_SEED + 1) == "test"
    assert (first_seed("tune"), first_seed("test")) == (1, LAST_TUNE_SEED + 1)
    check_seed_range("test", first_seed("test"), 500)
    with pytest.raises(ValueError, match=r"first_seed: seeds 1–25 are not all in the test split"):
        check_seed_range("test", 1, 25)
    with pytest.raises(ValueError, match="not all in the tune split"):
        check_seed_range("tune", LAST_TUNE_SEED - 2, 5)  # runs over into test
    with pytest.raises(ValueError, match=r"^split: must be one of"):
        first_seed("validation")
    with pytest.raises(ValueError, match=r"^seed: must be an integer >= 1"):
        split_of_seed(0)


def test_every_kind_has_enough_disjoint_names_per_split() -> None:
    v = vocabulary()
    assert {"fan", "vent", "window", "door", "sheet", "torch"} <= set(v.kinds)
    every: dict[str, set[str]] = {s: set() for s in SPLITS}
    for k in v.kinds.values():
        for split in SPLITS:
            names = k.names(split)
            assert len(names) >= MIN_NAMES_PER_SPLIT
            every[split] |= {n.casefold() for n in names}
    assert not every["tune"] & every["test"]
    alikes = {a.casefold() for c in v.classes.values() for a in c.look_alikes}
    assert not alikes & (every["tune"] | every["test"])


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["kind"]["fan"].update(test=d["kind"]["fan"]["test"][:5]), "needs >= 6"),
        (
            lambda d: d["kind"]["fan"]["test"].append("pedestal floor fan"),
            "is also in kind.fan.tune",
        ),
        (lambda d: d["kind"]["vent"]["tune"].append("Box Fan"), "is also in kind.fan.test"),
        (lambda d: d["kind"]["fan"].update({"class": "spinner"}), r"kind.fan: 'class' must name"),
        (lambda d: d["class"]["box"]["look_alikes"].append("parcel"), "are vocabulary names"),
        (lambda d: d["kind"]["fan"].update(tune="fan"), "expected a list of non-empty names"),
        (lambda d: d["class"]["box"].pop("looks"), r"class.box: needs a 'looks'"),
    ],
)
def test_a_broken_vocabulary_is_refused_naming_the_entry(edit, message) -> None:
    data = copy.deepcopy(_raw())
    edit(data)
    with pytest.raises(ValueError, match=message):
        parse_vocabulary(data)


def _warehouse_names(seed: int) -> set[str]:
    s = generate(seed)
    return {h.label for h in s.hazards} | {c.label for c in s.clutter}


def _corridor_names(seed: int) -> set[str]:
    s = generate_corridor(seed)
    return {x.label for x in (*s.surfaces, *s.torches, *s.objects)}


@pytest.mark.parametrize("make", [_warehouse_names, _corridor_names])
def test_worlds_take_their_names_from_their_seeds_split_only(make) -> None:
    v = vocabulary()
    tune = {n for k in v.kinds.values() for n in k.tune}
    test = {n for k in v.kinds.values() for n in k.test}
    seen_tune = set().union(*(make(s) for s in TUNE_SEEDS))
    seen_test = set().union(*(make(s) for s in TEST_SEEDS))
    assert seen_tune <= tune and seen_test <= test
    assert len(seen_tune) >= 20 and len(seen_test) >= 20  # the vocabularies are used


def test_every_name_looks_like_its_kinds_appearance_class() -> None:
    v = vocabulary()
    for k in v.kinds.values():
        for name in (*k.tune, *k.test):
            assert appearance_class(name).name == k.appearance, name


def test_warehouse_layouts_vary_within_the_protocol_ranges() -> None:
    widths, heights = set(), set()
    for seed in (*TUNE_SEEDS, *TEST_SEEDS, 7, 8, 9):
        w = generate(seed).world
        width, rack_h = w.aisles[0].width_m, w.racks[0].size_m[2]
        assert 2.6 <= width <= 3.8 and 3.5 <= rack_h <= 5.0 and w.size_m[2] > rack_h
        widths.add(width)
        heights.add(rack_h)
    assert len(widths) >= 5 and len(heights) >= 5
    fixed = generate(1, WarehouseConfig(aisle_width_m=3.0, rack_height_m=4.0, ceiling_height_m=6.0))
    assert {a.width_m for a in fixed.world.aisles} == {3.0} and fixed.world.size_m[2] == 6.0


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"aisle_width_m": (3.0, 2.0)}, r"aisle_width_m: need finite min <= max"),
        ({"aisle_width_m": (0.0, 2.0)}, r"aisle_width_m: must be > 0"),
        ({"rack_height_m": "tall"}, r"rack_height_m: expected a number or a \(min, max\) pair"),
        ({"rack_height_m": 3.0, "ceiling_height_m": (3.8, 7.0)}, "0.5 m above the 3.5 m passage"),
        ({"rack_height_m": (4.0, 6.0)}, "rack_height_m: must be below ceiling_height_m"),
    ],
)
def test_bad_layout_ranges_are_refused(fields, message) -> None:
    with pytest.raises(ValueError, match=message):
        WarehouseConfig(**fields)
