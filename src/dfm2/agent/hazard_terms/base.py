"""What a hazard term is, what it is given, and the registry of terms by name.

A hazard term turns what the fast loop knows — the tracked instances of danger
library entries (with their transferred fields) and the grounded hazards of the
anticipative lister — into the :class:`~dfm2.planning.HazardCost` the shared
planner weighs, or None for geometry only. A term is a :class:`HazardTerm`
subclass, registered by name::

    class KeepOutBand(HazardTerm):
        builds_cost = True  # the default; uses nothing the fast loop perceives

        def build(self, ctx: HazardContext) -> HazardCost | None:
            return MyBandCost(...)

    register_hazard_term("keep-out-band", KeepOutBand)
    register_method("mine", lambda: AgentConfig(hazard_term="keep-out-band"))

The class declares what it needs; the fast loop provides exactly that:

* ``uses_library`` — the semantic hazard map of the danger library's entries is
  built and refreshed (``ctx.tracks``);
* ``uses_fields`` — the entries' learned fields transferred to those tracks
  (``ctx.fields()``; implies ``uses_library``);
* ``uses_lister`` — the anticipative lister runs and its grounded hazards are
  tracked (``ctx.listed``);
* ``needs_perception`` — camera frames are encoded (default: any of the above);
* ``builds_cost`` — False only for a term that never yields a cost (``"none"``),
  which lets the agent skip the hazard step;
* ``observes`` — :meth:`HazardTerm.observe` is called every armed control tick with
  ν and θ (a term that learns from what the robot felt where).

A term is constructed once per agent with the agent's config (``term(config)``);
its own settings are its constructor's business (built-in terms read
``config.hazard``). :func:`build` is called whenever new instances or entries
arrived (every ``instances_every`` encoded frames, or after the library changed).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from dfm2.agent.hazard_map import InstanceTrack
from dfm2.agent.registry import Registry
from dfm2.disturbance import VoxelKernelField
from dfm2.planning import HazardCost

if TYPE_CHECKING:
    from dfm2.agent.anticipative import ListedEntry
    from dfm2.mapping import OccupancyMap
    from dfm2.planning import ReferencePath


@dataclass(frozen=True)
class HazardContext:
    """What the fast loop hands a term at a rebuild.

    t_s: sim time [s]; tracks: instances of library entries (empty unless the term
    ``uses_library`` or the slow loop maps); listed: (track, listed entry) pairs of
    the grounded anticipative hazards (empty unless ``uses_lister``); occupancy,
    reference: the planner's occupancy map and reference path (None when nothing is
    planned, e.g. a log replay) — what a keep-out needs to stay passable.
    """

    t_s: float
    tracks: Sequence[InstanceTrack]
    listed: Sequence[tuple[InstanceTrack, ListedEntry]]
    term: str
    transfer: Callable[[Sequence[InstanceTrack]], list[VoxelKernelField]] | None = None
    occupancy: OccupancyMap | None = None
    reference: ReferencePath | None = None

    def fields(self) -> list[VoxelKernelField]:
        """The learned field of every track whose entry has one, transferred to the
        track's voxels (cached by the fast loop; online learning feeds these)."""
        if self.transfer is None:
            raise ValueError(
                f"hazard_term {self.term!r}: ctx.fields() needs uses_fields = True on its class"
            )
        return self.transfer(list(self.tracks))


class HazardTerm(ABC):
    """One method's hazard term (module docstring); subclasses set the flags."""

    uses_library: ClassVar[bool] = False
    uses_fields: ClassVar[bool] = False
    uses_lister: ClassVar[bool] = False
    builds_cost: ClassVar[bool] = True
    observes: ClassVar[bool] = False

    def __init__(self, config: Any) -> None:
        self.config = config

    def observe(
        self, t_s: float, position_m: NDArray[np.float64], nu: float, threshold: float
    ) -> bool:
        """One control tick of what the robot felt (``observes`` terms only): ν and
        the monitor's θ at its position [m, world]; True when the cost must be rebuilt."""
        return False

    @classmethod
    def needs_perception(cls) -> bool:
        """Whether camera frames must be encoded for this term."""
        return cls.uses_library or cls.uses_fields or cls.uses_lister

    @classmethod
    def maps_library(cls) -> bool:
        """Whether the danger library's semantic hazard map must be kept."""
        return cls.uses_library or cls.uses_fields

    @abstractmethod
    def build(self, ctx: HazardContext) -> HazardCost | None:
        """The planner's hazard cost now (None: nothing to avoid)."""


def _is_term_class(cls: Any) -> bool:
    return isinstance(cls, type) and issubclass(cls, HazardTerm)


HAZARD_TERMS: Registry[type[HazardTerm]] = Registry(
    "hazard_term",
    kind="hazard term",
    arg="cls",
    expected="a HazardTerm subclass",
    accepts=_is_term_class,
    hint=" (add one with dfm2.agent.register_hazard_term)",
)


def register_hazard_term(name: str, cls: type[HazardTerm], *, overwrite: bool = False) -> None:
    """Make ``cls`` the hazard term called ``name`` (``AgentConfig.hazard_term``);
    refuses to replace a registered one unless ``overwrite``."""
    HAZARD_TERMS.add(name, cls, overwrite=overwrite)


def hazard_term_class(name: str, where: str = "hazard_term") -> type[HazardTerm]:
    """The class registered as ``name``; an unknown name is refused listing the known."""
    return HAZARD_TERMS.lookup(name, where)
