"""What both worlds record: a per-step log of named columns and an episode's result.

An embodiment's log is a dataclass of list fields (one per column) with its own
``append``; :class:`StepLog` stacks and saves them. Its result is a frozen dataclass
with an ``outcome`` ("goal" is success) that :class:`EpisodeRecord` turns into JSON.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from numpy.typing import NDArray


class StepLog:
    """Mixin for a dataclass whose fields are per-step lists of numbers or arrays."""

    def __len__(self) -> int:
        return len(self.t_s)  # type: ignore[attr-defined]

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        """Every column stacked along a leading time axis T (an empty column is (0,))."""
        out = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            values = getattr(self, f.name)
            out[f.name] = np.asarray(values, dtype=float) if values else np.zeros((0,))
        return out

    def save(self, path: str | Path) -> Path:
        """Write the arrays as a compressed ``.npz``."""
        path = Path(path)
        np.savez_compressed(path, **self.arrays())
        return path


class EpisodeRecord:
    """Mixin for a frozen result dataclass with an ``outcome`` field."""

    outcome: str

    @property
    def success(self) -> bool:
        """Reached the goal without crashing."""
        return self.outcome == "goal"

    def to_json(self) -> str:
        """The record as JSON text."""
        return json.dumps(dataclasses.asdict(self))  # type: ignore[call-overload]


def path_length_m(positions_m: NDArray[np.float64]) -> float:
    """Length [m] of the polyline through (T, k) positions (0 for fewer than two)."""
    P = np.asarray(positions_m, dtype=float)
    return float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum()) if len(P) > 1 else 0.0


def last_time_s(t_s: NDArray[np.float64]) -> float:
    """The last time stamp [s] of a log (0 for an empty one)."""
    return float(t_s[-1]) if len(t_s) else 0.0
