"""Where a named cause is: the attribution benchmark's location scoring.

An answer is right when the object it names is the one that hurt the robot — not
when its words equal the truth's. Each output description is localised the way the
dfm2 agent localises a reasoner's answer (:func:`~dfm2.agent.stages.localise_description`:
Eq. 2 on dense features, the voxel cluster nearest where the breach began) on the
frames the agent would use (:func:`~dfm2.agent.stages.localisation_views`; for a
listed hazard, the view that listed it), with the features the dataset's perception
model gives them (its preset, re-run on the stored frames with the simulator's truth
of them: a frame's draws depend on its truth and time only, so they are the ones
the dataset was built with). The output is correct when
at least ``min_fraction`` of its cause voxels lie within ``margin_m`` of the true
object's box(es). A description that localises nowhere is wrong.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import check_positive
from dfm2.monitor.buffer import Frame
from dfm2.perception.base import DenseFeatures
from dfm2.sim.core.geometry import BoxSet
from dfm2.sim.core.truth import SceneTruth
from dfm2.sim.perception import SimulatedPerception


@dataclass(frozen=True)
class LocationScoring:
    """margin_m: how far [m] outside the true box a cause voxel still counts as on the
    object (a 0.2 m voxel's centre, mask bleed at patch resolution); min_fraction:
    share of the cause voxels that must be on it."""

    margin_m: float = 0.3
    min_fraction: float = 0.5

    def __post_init__(self) -> None:
        check_positive(self.margin_m, "margin_m", allow_zero=True)
        if not 0.0 < self.min_fraction <= 1.0:
            raise ValueError(f"min_fraction: must be in (0, 1], got {self.min_fraction}")


def on_object(voxels_m: NDArray[np.float64], boxes: BoxSet, scoring: LocationScoring) -> bool:
    """Whether the cause voxels (V, 3) [m] lie on the true object's boxes."""
    if not len(voxels_m) or not len(boxes):
        return False
    gap = boxes.signed_distance(voxels_m).min(axis=1)
    return float(np.mean(gap <= scoring.margin_m)) >= scoring.min_fraction


class CauseLocator:
    """Localises descriptions on a dataset's frames with its perception model and the
    dfm2 agent's localisation settings (``agent_config``, default the ``dfm2`` method's)."""

    def __init__(self, perception: SimulatedPerception, agent_config: Any = None) -> None:
        if agent_config is None:
            from dfm2.agent import method_config

            agent_config = method_config("dfm2")
        self.perception = perception
        self.agent_config = agent_config
        self._bound: SceneTruth | None = None
        self._features: dict[tuple[int, float], tuple[SceneTruth, DenseFeatures]] = {}
        self._text: dict[str, NDArray[np.float32]] = {}

    def voxels(
        self,
        description: str,
        frames: Sequence[Frame],
        truth: SceneTruth,
        near_m: NDArray[np.float64],
        candidates: Sequence[Any] = (),
    ) -> NDArray[np.float64]:
        """(V, 3) cause voxel centres [m] of ``description`` on ``frames`` (whose truth
        ``truth`` holds), the cluster nearest ``near_m`` (3,); (0, 3) if none. Grounded
        as the agent grounds a reasoner's answer: by the named one of ``candidates``'
        appearance if it is one, else by the description's text
        (:func:`~dfm2.agent.stages.cause_query`)."""
        from dfm2.agent.stages import cause_query, localise_description

        if not frames:
            return np.zeros((0, 3))
        pairs = []
        for f in frames:
            key = (id(truth), float(f.t_s))
            if key not in self._features:  # kept with its truth, so the id stays its own
                if truth is not self._bound:
                    self.perception.bind(truth)
                    self._bound = truth
                self._features[key] = (truth, self.perception.encode_frame(f))
            pairs.append((self._features[key][1], f))
        if candidates:
            query = cause_query(description, candidates, self.perception.encode_text)
        else:
            if description not in self._text:
                self._text[description] = self.perception.encode_text([description])[0]
            query = self._text[description]
        loc, _ = localise_description(query, pairs, near_m, self.agent_config)
        return loc.voxel_centers_m
