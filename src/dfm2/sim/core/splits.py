"""Tune and test splits of the generated worlds: disjoint seeds and disjoint names.

A result measured on the worlds its constants were chosen on is not a result, so the
generators (warehouse and corridor) draw every mission from one of two splits:

* ``"tune"`` — seeds 1 … 100 000, for development and for every constant chosen by
  measurement (dfm2's and the baselines'). The benchmark seeds 1–25 that dfm2's
  mechanisms were developed on are tune seeds.
* ``"test"`` — seeds above 100 000 (trial k of a test run is seed 100 001 + k), for
  the reported results: ``dfm2 bench`` and ``dfm2 attribution`` run it by default.

A seed's split decides the *names* its world's objects get: every kind of object
(fan, vent, window, door; sheet, torch; each clutter, decoy and wall-object kind)
takes each object's name from the kind's vocabulary of that split
(``data/vocabulary.toml``: ≥ 6 natural names per kind and split, disjoint between
the splits). What an object *looks* like — its appearance class, from which the
simulated perception's features come — does not depend on the split.
"""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

SPLITS = ("tune", "test")
LAST_TUNE_SEED = 100_000
MIN_NAMES_PER_SPLIT = 6


def check_split(split: str) -> str:
    """``split`` if it names a split, else ``ValueError`` naming the choices."""
    if split not in SPLITS:
        raise ValueError(f"split: must be one of {SPLITS}, got {split!r}")
    return split


def split_of_seed(seed: int) -> str:
    """The split a world seed (an integer >= 1) belongs to."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 1:
        raise ValueError(f"seed: must be an integer >= 1, got {seed!r}")
    return "tune" if seed <= LAST_TUNE_SEED else "test"


def first_seed(split: str) -> int:
    """The seed of trial 0 of a run on ``split`` (1 or 100 001)."""
    return 1 if check_split(split) == "tune" else LAST_TUNE_SEED + 1


def check_seed_range(split: str, first: int, count: int) -> None:
    """``ValueError`` unless seeds ``first`` … ``first + count - 1`` all lie in ``split``."""
    last = first + max(count, 1) - 1
    if split_of_seed(first) != check_split(split) or split_of_seed(last) != split:
        lo, hi = (1, LAST_TUNE_SEED) if split == "tune" else (LAST_TUNE_SEED + 1, None)
        where = f"{lo}–{hi}" if hi else f"≥ {lo}"
        raise ValueError(
            f"first_seed: seeds {first}–{last} are not all in the {split} split (seeds {where})"
        )


@dataclass(frozen=True)
class AppearanceSpec:
    """What the objects of one appearance class look like: ``looks`` (a short visual
    description), ``look_alikes`` (what a detector calls them by mistake) and the
    fixed ``labels`` of structure in this class (racks, walls)."""

    name: str
    looks: str
    look_alikes: tuple[str, ...]
    labels: tuple[str, ...] = ()


@dataclass(frozen=True)
class KindVocabulary:
    """The names objects of one kind get, per split, and their appearance class."""

    kind: str
    appearance: str
    tune: tuple[str, ...]
    test: tuple[str, ...]

    def names(self, split: str) -> tuple[str, ...]:
        """The kind's names in ``split``."""
        return self.tune if check_split(split) == "tune" else self.test


@dataclass(frozen=True)
class Vocabulary:
    """Every kind's names and every appearance class (see the module docstring)."""

    kinds: dict[str, KindVocabulary]
    classes: dict[str, AppearanceSpec]

    def kind(self, kind: str) -> KindVocabulary:
        """The vocabulary of ``kind`` (``KeyError`` naming the known kinds)."""
        if kind not in self.kinds:
            raise KeyError(f"kind: no vocabulary for {kind!r}; known: {sorted(self.kinds)}")
        return self.kinds[kind]

    def names(self, kind: str, split: str) -> tuple[str, ...]:
        """The names of ``kind`` in ``split``."""
        return self.kind(kind).names(split)

    def draw(self, rng: np.random.Generator, kind: str, split: str) -> str:
        """One name of ``kind`` in ``split``, uniformly."""
        names = self.names(kind, split)
        return names[int(rng.integers(len(names)))]

    def labels_of_class(self, appearance: str) -> tuple[str, ...]:
        """Every name (both splits) whose objects look like ``appearance``."""
        out = list(self.classes[appearance].labels)
        for v in self.kinds.values():
            if v.appearance == appearance:
                out += [*v.tune, *v.test]
        return tuple(dict.fromkeys(out))


def _strings(where: str, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise ValueError(f"{where}: expected a list of non-empty names, got {value!r}")
    if len(set(value)) != len(value):
        raise ValueError(f"{where}: repeated names in {value!r}")
    return tuple(value)


def parse_vocabulary(data: dict[str, Any]) -> Vocabulary:
    """A :class:`Vocabulary` from the TOML table layout of ``data/vocabulary.toml``,
    checked: every kind names a known class and has ≥ 6 names per split, the splits
    are disjoint, and no look-alike is a vocabulary name."""
    classes = {}
    for name, c in data.get("class", {}).items():
        where = f"class.{name}"
        if not isinstance(c, dict) or not isinstance(c.get("looks"), str):
            raise ValueError(f"{where}: needs a 'looks' description")
        alikes = _strings(f"{where}.look_alikes", c.get("look_alikes", []))
        labels = _strings(f"{where}.labels", c.get("labels", []))
        classes[name] = AppearanceSpec(name, c["looks"], alikes, labels)
    kinds = {}
    seen: dict[str, str] = {}
    for kind, k in data.get("kind", {}).items():
        where = f"kind.{kind}"
        if not isinstance(k, dict) or k.get("class") not in classes:
            raise ValueError(f"{where}: 'class' must name one of the [class.*] tables")
        splits = {s: _strings(f"{where}.{s}", k.get(s)) for s in SPLITS}
        for s, names in splits.items():
            if len(names) < MIN_NAMES_PER_SPLIT:
                raise ValueError(f"{where}.{s}: needs >= {MIN_NAMES_PER_SPLIT} names")
            for n in names:
                other = seen.setdefault(n.casefold(), f"{where}.{s}")
                if other != f"{where}.{s}":
                    raise ValueError(f"{where}.{s}: {n!r} is also in {other}")
        kinds[kind] = KindVocabulary(kind, k["class"], splits["tune"], splits["test"])
    for c in classes.values():
        clash = [a for a in c.look_alikes if a.casefold() in seen]
        if clash:
            raise ValueError(f"class.{c.name}.look_alikes: {clash} are vocabulary names")
    return Vocabulary(kinds, classes)


@functools.cache
def vocabulary() -> Vocabulary:
    """The packaged vocabulary (``dfm2/sim/core/data/vocabulary.toml``)."""
    text = resources.files("dfm2.sim.core").joinpath("data/vocabulary.toml").read_text()
    return parse_vocabulary(tomllib.loads(text))
