"""What the simulator's objects look like, and what a camera model confuses them with.

A real dense encoder sees *appearance*: two fans look alike whatever a person calls
them, and a switched-off fan still looks like a fan. Each :class:`AppearanceClass`
groups the labels the generators give objects that look alike (every name of every
kind of that class, in both splits: :mod:`dfm2.sim.core.splits`), with a short
visual description and the look-alikes a detector mistakes them for. Its prototype
feature (:func:`class_prototypes`) is the mean MiniLM embedding of the description
and the class name — never of the labels, so what an object looks like does not
depend on what it is called: the language-aligned point a CLIP-style image feature
of such an object lands near. A label outside the catalogue (a user's own scenario)
is its own class, described by the label.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.splits import vocabulary


@dataclass(frozen=True)
class AppearanceClass:
    """name: the class; looks: what it looks like; labels: generator labels of objects
    of this class; look_alikes: names a detector gives it by mistake."""

    name: str
    looks: str
    labels: tuple[str, ...]
    look_alikes: tuple[str, ...] = ()


def _catalogue() -> tuple[AppearanceClass, ...]:
    v = vocabulary()
    return tuple(
        AppearanceClass(c.name, c.looks, v.labels_of_class(c.name), c.look_alikes)
        for c in v.classes.values()
    )


CATALOGUE: tuple[AppearanceClass, ...] = _catalogue()

_BY_LABEL = {label: c for c in CATALOGUE for label in c.labels}
_BY_NAME = {c.name: c for c in CATALOGUE}


def appearance_class(label: str) -> AppearanceClass:
    """The class of an object labelled ``label``; outside the catalogue, a class of
    its own named and described by the label, with no look-alikes."""
    if label in _BY_LABEL:
        return _BY_LABEL[label]
    return _BY_NAME.get(label, AppearanceClass(label, label, (label,)))


def class_prototypes(
    classes: Sequence[AppearanceClass],
    embed: Callable[[Sequence[str]], NDArray[np.float32]],
) -> NDArray[np.float32]:
    """(C, D) unit prototypes: per class the normalised mean embedding of its visual
    description and its name (a class outside the catalogue: of its label)."""
    out = []
    for c in classes:
        texts = list(dict.fromkeys((c.looks, c.name)))
        v = np.asarray(embed(texts), dtype=np.float32).mean(axis=0)
        out.append(v / max(float(np.linalg.norm(v)), 1e-12))
    return np.stack(out) if out else np.zeros((0, 0), np.float32)


def classes_of(labels: Iterable[str]) -> list[AppearanceClass]:
    """Distinct appearance classes of ``labels``, in first-seen order."""
    seen: dict[str, AppearanceClass] = {}
    for label in labels:
        c = appearance_class(label)
        seen.setdefault(c.name, c)
    return list(seen.values())
