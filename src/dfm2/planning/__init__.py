"""Planning (paper §V-B, §VI-B): the motion-primitive library and the DROAN-GL
trajectory-library planner shared by every method, and the hazard cost terms the
methods differ in.

* :class:`ReferencePath` — the global reference (straight segments).
* :class:`PrimitiveLibrary` — P primitives rolled out as one (P, T, 3) batch through
  a :class:`StepResponse` model of the robot's velocity loop (measured or first
  order), superposed over the :class:`CommandHistory` of what was sent.
* :class:`TrajectoryLibraryPlanner` — geometry + w·hazard cost, fallbacks
  (stop / rewind), plan commitment and the tracking command.
* Hazard terms: :class:`FieldHazardCost` (dfm2), :class:`SphereKeepOutCost`
  (dfm2-avoid-R, pro-active-avoid), :class:`GaussianHazardCost` (pro-active),
  :class:`SumCost`, :class:`RelaxedCost` (soft part scaled, keep-outs kept).
* :class:`DWAPlanner` — Dynamic Window Approach for the differential-drive ground
  robot (§VII), taking the same hazard terms; :func:`scan_to_points` (docs/dwa.md).

See docs/planning.md for the primitives, cost terms, commitment rule and ν.
"""

from dfm2.planning.base import (
    KEEP_OUT_COST,
    HazardCost,
    ObstacleDistance,
    Plan,
    Planner,
    PlanningScene,
)
from dfm2.planning.dwa import DWAConfig, DWAPlan, DWAPlanner, scan_to_points
from dfm2.planning.hazard_costs import (
    FieldHazardCost,
    GaussianHazardCost,
    RelaxedCost,
    SphereKeepOutCost,
    SumCost,
)
from dfm2.planning.library_costs import CostTable, CostWeights, check_feasibility, evaluate_rollout
from dfm2.planning.obstacles import BoxObstacles, PointObstacles
from dfm2.planning.primitives import PrimitiveLibrary, PrimitiveLibraryConfig, Rollout
from dfm2.planning.reference import ReferencePath
from dfm2.planning.response import QUADX_HORIZONTAL, CommandHistory, StepResponse
from dfm2.planning.trajectory_library import TrajectoryLibraryConfig, TrajectoryLibraryPlanner

__all__ = [
    "KEEP_OUT_COST",
    "QUADX_HORIZONTAL",
    "BoxObstacles",
    "CommandHistory",
    "CostTable",
    "CostWeights",
    "DWAConfig",
    "DWAPlan",
    "DWAPlanner",
    "FieldHazardCost",
    "GaussianHazardCost",
    "HazardCost",
    "ObstacleDistance",
    "Plan",
    "Planner",
    "PlanningScene",
    "PointObstacles",
    "PrimitiveLibrary",
    "PrimitiveLibraryConfig",
    "ReferencePath",
    "RelaxedCost",
    "Rollout",
    "SphereKeepOutCost",
    "StepResponse",
    "SumCost",
    "TrajectoryLibraryConfig",
    "TrajectoryLibraryPlanner",
    "check_feasibility",
    "evaluate_rollout",
    "scan_to_points",
]
