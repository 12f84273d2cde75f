"""The fast loop (paper §IV-A, §V-B): perception → map → hazard term → planner command.

Per camera frame: depth into the occupancy map (every ``occupancy_pixel_stride``-th
pixel); every ``perception_every``-th frame the dense encoder's features, a hotspot
search against the danger library's embeddings, and the hot pixels into the
semantic voxel map (:class:`~dfm2.agent.hazard_map.HazardVoxelMap`); the pro-active
baselines ground their listed hazards the same way
(:class:`~dfm2.agent.anticipative.AnticipativeHazards`). Every ``instances_every``
encoded frames the instances are re-extracted and the method's hazard term is
rebuilt (the method's :class:`~dfm2.agent.hazard_terms.HazardTerm`). Every control tick the shared
trajectory-library planner steps with the reference from the mission spec.

ν: :meth:`FastLoop.tracking_error` is ‖x_obs(t) − x_plan(t)‖ with x_plan the
position the planner's *committed* plan prescribes at t, evaluated before this
tick's planner step, i.e. against the plan the robot was flying (a new plan starts
at x_obs, so evaluating after a switch would always give 0).
"""

from __future__ import annotations

import time
from collections import defaultdict
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2.agent.anticipative import AnticipativeHazards, ListedEntry
from dfm2.agent.config import AgentConfig
from dfm2.agent.hazard_map import HazardVoxelMap, InstanceTrack
from dfm2.agent.hazard_terms import HazardContext, HazardTerm, hazard_term_class
from dfm2.agent.instance_fields import InstanceFields
from dfm2.library import DangerLibrary
from dfm2.mapping import OccupancyMap, OccupancyMapConfig
from dfm2.monitor.buffer import Frame
from dfm2.perception import DenseFeatures, DenseLanguageEncoder, ObjectDetector
from dfm2.planning import (
    HazardCost,
    PlanningScene,
    ReferencePath,
    RelaxedCost,
    TrajectoryLibraryPlanner,
)
from dfm2.reasoning.base import HazardLister
from dfm2.types import RobotState, VelocityCommand


class FastLoop:
    """Occupancy, semantic hazard map, hazard term and planner of one agent."""

    def __init__(
        self,
        config: AgentConfig,
        library: DangerLibrary,
        encoder: DenseLanguageEncoder | None,
        lister: HazardLister | None = None,
        detector: ObjectDetector | None = None,
    ) -> None:
        self.config, self.library, self.encoder = config, library, encoder
        dim = library.embedding_dim
        c = config
        self.term: HazardTerm = hazard_term_class(c.hazard_term)(c)

        self.hazard_map = HazardVoxelMap(dim, c.perception)
        self.fields = InstanceFields(library, c.transfer)
        self.anticipative: AnticipativeHazards | None = None
        if c.anticipative and encoder is not None and lister is not None:
            amap = HazardVoxelMap(dim, c.perception)
            self.anticipative = AnticipativeHazards(encoder, lister, amap, c, detector)
        self.planner = self._new_planner(c.planner.trajectory.robot_radius_m)
        self.reference: ReferencePath | None = None
        self.plans = True  # False: nothing is planned (a log replay), so no occupancy map
        self.reset(None, perceive=False)

    def _new_planner(self, robot_radius_m: float) -> TrajectoryLibraryPlanner:
        """The planner for a robot of this radius, at the configured cruise speed."""
        primitives, cfg = self.config.planner.library_configs(robot_radius_m)
        return TrajectoryLibraryPlanner(primitives, cfg)

    # ------------------------------------------------------------------ lifecycle
    def reset(
        self,
        reference: ReferencePath | None,
        *,
        perceive: bool,
        robot_radius_m: float = 0.25,
        goal_tolerance_m: float = 0.0,
    ) -> None:
        """Fresh maps and plan; ``perceive`` switches semantic perception on (mission);
        ``goal_tolerance_m``: the mission is done this close to the goal [m]."""
        c = self.config
        self.goal_tolerance_m = float(goal_tolerance_m)
        if robot_radius_m != self.planner.config.robot_radius_m:
            self.planner = self._new_planner(robot_radius_m)
        self.planner.reset()
        self.reference = reference
        self.occupancy = OccupancyMap(
            OccupancyMapConfig(
                voxel_size_m=c.perception.voxel_size_m, max_range_m=c.perception.max_range_m
            )
        )
        self.hazard_map.reset(len(self.library))
        self.fields.reset()
        if self.anticipative is not None:
            self.anticipative.reset()
        self.perceive_on = bool(perceive) and self.encoder is not None and c.needs_perception
        self._frames = 0
        self._encoded = 0
        self._hazard: HazardCost | None = None
        self._hazard_dirty = True
        self.last_nu: float | None = None
        self._window_start: tuple[float, float] | None = None  # (goal distance [m], t [s])
        self._relief = 1.0
        self.ms: dict[str, list[float]] = defaultdict(list)

    # ------------------------------------------------------------------ perception
    def on_frame(self, frame: Frame) -> DenseFeatures | None:
        """Integrate one camera frame; returns its dense features if it was encoded."""
        c = self.config
        t0 = time.perf_counter()
        if self.plans:  # the occupancy map is the planner's
            self.occupancy.integrate_depth(
                frame.depth_m,
                frame.K,
                frame.T_world_cam,
                pixel_stride=c.perception.occupancy_pixel_stride,
            )
        t1 = time.perf_counter()
        self.ms["occupancy"].append(1e3 * (t1 - t0))
        self._frames += 1
        if not self.perceive_on or (self._frames - 1) % c.perception.perception_every:
            return None
        assert self.encoder is not None
        feats = self.encoder.encode_frame(frame)
        t2 = time.perf_counter()
        if self.term.maps_library() or c.slow_loop:
            self.hazard_map.integrate(feats, frame, self.library.embeddings())
        if self.anticipative is not None:
            self.anticipative.on_frame(float(frame.t_s), frame, feats)
        self._encoded += 1
        if self._encoded % c.perception.instances_every == 0:
            self._hazard_dirty = True
        t3 = time.perf_counter()
        self.ms["encode"].append(1e3 * (t2 - t1))
        self.ms["semantic"].append(1e3 * (t3 - t2))
        return feats

    def seed_cause(self, entry_id: str, centers_m: NDArray[np.float64], t_s: float) -> None:
        """Put a freshly learned cause's voxels into the hazard map (column of
        ``entry_id``) so it is an instance at once."""
        column = self.library.entry_ids.index(entry_id)
        emb = self.library.get(entry_id).embedding
        self.hazard_map.seed(centers_m, emb, column, t_s)
        self._hazard_dirty = True

    def mark_dirty(self) -> None:
        """The library changed: rebuild the hazard term at the next tick."""
        self._hazard_dirty = True

    # ------------------------------------------------------------------ hazards
    @property
    def tracks(self) -> list[InstanceTrack]:
        """Instances of library entries found so far (as of the last refresh)."""
        return self.hazard_map.tracks

    def hazard(self, t_s: float) -> HazardCost | None:
        """The method's hazard term, rebuilt when new instances or entries arrived."""
        if not self._hazard_dirty:
            return self._hazard
        t0 = time.perf_counter()
        self._hazard_dirty = False
        c, term = self.config, self.term
        tracks: list[InstanceTrack] = []
        listed: list[tuple[InstanceTrack, ListedEntry]] = []
        if term.maps_library() or (c.slow_loop and self.perceive_on):
            tracks = self.hazard_map.refresh(t_s)
        if term.uses_lister and self.anticipative is not None:
            entries = self.anticipative.entries
            listed = [(tr, entries[tr.entry_index]) for tr in self.anticipative.tracks(t_s)]
        ctx = HazardContext(
            t_s,
            tracks if term.maps_library() else [],
            listed,
            c.hazard_term,
            self.fields.fields_for if term.uses_fields else None,
            self.occupancy if self.plans else None,
            self.reference,
        )
        cost = term.build(ctx)
        self._hazard = cost
        self.ms["hazard_build"].append(1e3 * (time.perf_counter() - t0))
        return cost

    # ------------------------------------------------------------------ control
    def tracking_error(
        self, state: RobotState, t_s: float
    ) -> tuple[float | None, NDArray[np.float64]]:
        """(ν, x_plan): distance from the committed plan's position at ``t_s`` (None
        before the first plan, x_plan = x_obs then)."""
        x = np.asarray(state.position_m, dtype=float)
        plan = self.planner.committed
        if plan is None:
            self.last_nu = None
            return None, x.copy()
        x_plan = plan.position_at(t_s)
        self.last_nu = float(np.linalg.norm(x - x_plan))
        return self.last_nu, x_plan

    def hazard_relief(self, position_m: NDArray[np.float64], t_s: float) -> float:
        """Weight on the hazard term this tick, judged once per ``stall_window_s``:
        a window in which the distance to the goal shrank by less than
        ``stall_progress_m`` multiplies it by ``stall_relief``; a window with that
        much progress undoes one such step (back up to 1). A goal inside a predicted
        hazard is still the goal: without this the robot hovers in front of it until
        the mission times out. Recovering one step per window (not at once) keeps a
        robot that has started to descend onto such a goal from being scared off it
        half-way. Within ``goal_fade_radius_m`` (horizontal) of the goal the weight
        falls linearly to 0 at the goal tolerance (horizontal distance ``tol``: at
        most (d − tol) / (radius − tol)), so a robot that is over the goal descends
        onto it whatever is predicted there. Hard keep-outs stay hard
        (:class:`~dfm2.planning.RelaxedCost`)."""
        c = self.config
        if self.reference is None:
            return 1.0
        offset = np.asarray(position_m, float) - self.reference.goal_m
        fade = 1.0
        if c.planner.goal_fade_radius_m > 0:
            # a tolerance as wide as the fade would leave no ramp: cap it at half
            tol = min(self.goal_tolerance_m, 0.5 * c.planner.goal_fade_radius_m)
            d_h = float(np.hypot(offset[0], offset[1]))
            fade = float(np.clip((d_h - tol) / (c.planner.goal_fade_radius_m - tol), 0.0, 1.0))
        if c.planner.stall_window_s <= 0:
            return fade
        d = float(np.linalg.norm(offset))
        if self._window_start is None:
            self._window_start = (d, t_s)
        d0, t0 = self._window_start
        if t_s - t0 >= c.planner.stall_window_s:
            if d0 - d < c.planner.stall_progress_m:
                self._relief *= c.planner.stall_relief
            elif c.planner.stall_relief > 0:
                self._relief = min(1.0, self._relief / c.planner.stall_relief)
            else:
                self._relief = 1.0
            self._window_start = (d, t_s)
        return min(self._relief, fade)

    def step(self, state: RobotState, t_s: float, hazard: HazardCost | None) -> VelocityCommand:
        """One planner tick along the mission reference (hover without one); the
        hazard term is weighted by :meth:`hazard_relief`."""
        if self.reference is None:
            return VelocityCommand()
        t0 = time.perf_counter()
        relief = self.hazard_relief(state.position_m, t_s)
        if hazard is not None and relief < 1.0:
            hazard = RelaxedCost(hazard, relief)
        scene = PlanningScene(self.reference, self.occupancy, hazard)
        cmd = self.planner.step(state, t_s, scene)
        self.ms["planner"].append(1e3 * (time.perf_counter() - t0))
        return cmd

    def timings(self) -> dict[str, Any]:
        """Mean and max wall time [ms] of each fast-loop stage (per call)."""
        return {
            k: {
                "mean_ms": round(float(np.mean(v)), 3),
                "max_ms": round(float(np.max(v)), 3),
                "calls": len(v),
            }
            for k, v in self.ms.items()
            if v
        }
