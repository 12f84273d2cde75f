"""A mission as a rerun recording (``--rerun PATH.rrd``): what the robot saw, did and
learned, in 3D and over time, for the rerun viewer (``rerun PATH.rrd``; docs/rerun.md).

:class:`RerunRecording` writes a ``.rrd`` file through rerun's file sink: no viewer is
spawned and nothing leaves the machine. It only reads — each step's observation and the
agent's state after it acted (pose, setpoint, ν, θ, committed plan, maps), and at the
end the agent's summary (events) and danger library (cause voxels, fields). It draws
no random numbers and changes nothing in the agent, so a mission runs the same with or
without it. Every entry is stamped on the timeline ``sim_time`` (seconds of simulated
or log time). The entity tree (world frame ENU, metres):

==============================  =====================================================
``world``                       view coordinates right-handed, z up (static)
``world/robot``                 Transform3D base_link → world, every control step
``world/trajectory``            LineStrips3D: the path flown, one point per step (end)
``world/plan/setpoint``         Points3D: the setpoint ν is measured against, each step
``world/plan/setpoints``        LineStrips3D: every setpoint, in order (end)
``world/plan/committed``        LineStrips3D: the planner's committed plan, each time
                                it changes (online runs; a replay plans nothing)
``world/map/occupancy``         Points3D: occupied voxel centres, ≤ 1 Hz and at the end
                                (online runs: the planner's map)
``world/map/semantic``          Points3D: the semantic voxel map, colour = best library
                                similarity, ≤ 1 Hz and at the end
``world/map/hotspots``          Points3D: the voxels this camera frame's hotspots fell in
``world/instances/<id>``        Points3D: a hazard instance the fast loop tracks (end)
``world/causes/<i>``            Points3D: event i's cause voxels V, when its entry landed
``world/fields/entry-<k>``      Points3D: library entry k's learned field μ(x) on a grid
                                over its support (colour = μ), when the entry landed
``world/fields/instance-<id>``  the same field moved onto a re-identified instance
``world/camera``                Transform3D camera → world and Pinhole (optical, RDF)
``world/camera/rgb``            Image (JPEG) of each frame
``world/camera/depth``          DepthImage [m] of each frame (0 = no return)
``signal/nu``                   Scalars ν [m], each step
``signal/theta``                Scalars θ [m], each step
``events``                      TextLog: each event's onset (peak ν, cause) and offset
                                (cause, fitted ℓxy, ℓz, A, b, or why it was skipped)
==============================  =====================================================
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from dfm2.disturbance import VoxelKernelField
from dfm2.eval.common.rerun_scene import (
    best_scores,
    blueprint,
    event_lines,
    field_cloud,
    value_colors,
)
from dfm2.monitor.buffer import Frame
from dfm2.types import Observation

TIMELINE = "sim_time"
_INSTALL = "--rerun: recording needs the 'rerun-sdk' package: pip install 'dfm2[viz]'"
_GREY, _ORANGE, _RED, _BLUE = (150, 150, 150), (255, 140, 0), (220, 30, 30), (40, 110, 255)


def check_new_recording(path: str | Path, flag: str = "--rerun") -> Path:
    """``path`` as a Path if a recording may be created there: it ends in ``.rrd``,
    does not exist (a recording is never overwritten) and its folder does; else an
    error naming ``flag`` and the path."""
    p = Path(path)
    if p.suffix != ".rrd":
        raise ValueError(f"{flag}: {p}: a rerun recording is a file ending in .rrd")
    if p.exists():
        raise FileExistsError(
            f"{flag}: {p} exists; a recording is never overwritten, choose a new path"
        )
    if not p.parent.is_dir():
        raise FileNotFoundError(f"{flag}: folder {p.parent} does not exist")
    return p


def _rerun() -> Any:
    try:
        import rerun as rr
    except ImportError as exc:  # pragma: no cover - the viz extra is installed in CI
        raise ImportError(f"{_INSTALL} ({exc})") from exc
    return rr


class RerunRecording:
    """A ``.rrd`` file being written (module docstring); a context manager.

    Parameters
    ----------
    path: the file to create, ending in ``.rrd`` (must not exist: a recording is
        never overwritten; its folder must exist).
    map_every_s: the maps are logged at most this often [s of sim time] (and at the end).
    flag: the option named in errors.
    """

    def __init__(
        self, path: str | Path, *, map_every_s: float = 1.0, flag: str = "--rerun"
    ) -> None:
        self.path = check_new_recording(path, flag)
        if not map_every_s > 0:
            raise ValueError(f"map_every_s: must be > 0 [s], got {map_every_s!r}")
        rr = self._rr = _rerun()
        self.map_every_s = float(map_every_s)
        self.stream: Any = rr.RecordingStream("dfm2")
        self.stream.save(self.path, default_blueprint=blueprint(rr))
        self._log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._log("world/robot", rr.TransformAxes3D(0.5), static=True)
        self._log("signal/nu", rr.SeriesLines(names="ν", colors=_BLUE), static=True)
        self._log("signal/theta", rr.SeriesLines(names="θ", colors=_RED), static=True)
        self._agent: Any = None
        self._t_first: float | None = None
        self._t_last = 0.0
        self._positions: list[NDArray[np.float64]] = []
        self._setpoints: list[NDArray[np.float64]] = []
        self._plan: Any = None
        self._map_t = -np.inf
        self._hot_shown = False
        self._semantic_version: tuple[int, int] = (0, -1)  # (id of the map, its version)

    # ------------------------------------------------------------------ writing
    def _log(self, entity: str, *archetypes: Any, static: bool = False) -> None:
        self.stream.log(entity, *archetypes, static=static)

    def _at(self, t_s: float) -> None:
        self.stream.set_time(TIMELINE, duration=float(t_s))

    def on_step(self, obs: Observation, agent: Any) -> None:
        """A mission's ``on_step(obs, agent)``: log this step (right after the agent
        acted on ``obs``): pose, setpoint, ν, θ, the committed plan, the camera frame
        and its hotspots, and the maps when ``map_every_s`` has passed."""
        rr = self._rr
        t = float(obs.t_s)
        self._at(t)
        self._agent = agent
        self._t_first = t if self._t_first is None else self._t_first
        self._t_last = t
        x = np.asarray(obs.state.position_m, dtype=float).copy()
        self._positions.append(x)
        q = Rotation.from_euler("xyz", np.asarray(obs.state.attitude_rpy_rad, float)).as_quat()
        self._log("world/robot", rr.Transform3D(translation=x, quaternion=q))
        setpoint = agent.planned_position_m
        if setpoint is not None:
            sp = np.asarray(setpoint, dtype=float).copy()
            self._setpoints.append(sp)
            self._log("world/plan/setpoint", rr.Points3D([sp], radii=0.06, colors=_ORANGE))
        nu = agent.tracking_error_m
        if nu is not None:
            self._log("signal/nu", rr.Scalars(float(nu)))
        calibration = getattr(agent, "calibration", None)
        if calibration is not None:
            self._log("signal/theta", rr.Scalars(float(calibration.threshold)))
        fast = getattr(agent, "fast", None)
        if fast is not None:
            self._log_plan(fast)
        if obs.frame is not None:
            self.log_frame(obs.frame)
            if fast is not None:
                self._log_hotspots(fast, float(obs.frame.t_s))
            self._at(t)
        if fast is not None and t - self._map_t >= self.map_every_s:
            self._log_maps(fast)
            self._map_t = t

    def log_frame(self, frame: Frame) -> None:
        """One camera frame at its capture time: the camera's pose and intrinsics,
        the colour image (JPEG) and the depth [m] (missing returns as 0)."""
        rr = self._rr
        self._at(frame.t_s)
        T = np.asarray(frame.T_world_cam, dtype=float)
        H, W = frame.depth_m.shape
        self._log(
            "world/camera",
            rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]),
            rr.Pinhole(
                image_from_camera=np.asarray(frame.K, float),
                resolution=[W, H],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.5,
            ),
        )
        self._log("world/camera/rgb", rr.Image(np.asarray(frame.rgb)).compress(jpeg_quality=90))
        d = np.asarray(frame.depth_m, dtype=np.float32)
        depth = np.where(np.isfinite(d) & (d > 0), d, 0.0).astype(np.float32)
        self._log("world/camera/depth", rr.DepthImage(depth, meter=1.0))

    def _log_plan(self, fast: Any) -> None:
        plan = fast.planner.committed
        if plan is not None and plan is not self._plan:
            self._plan = plan
            self._log("world/plan/committed", _strip(self._rr, plan.positions_m, _ORANGE, 0.02))

    def _log_hotspots(self, fast: Any, frame_t_s: float) -> None:
        """The voxels this frame's hot pixels were folded into (stamped with its time)."""
        semantic = fast.hazard_map.map
        version = (id(semantic), semantic.version)
        if version == self._semantic_version:
            if self._hot_shown:  # nothing was integrated: this frame has no hotspots
                self._log("world/map/hotspots", self._rr.Clear(recursive=False))
                self._hot_shown = False
            return
        self._semantic_version = version
        voxels = semantic.voxels()
        hot = voxels.stamps == frame_t_s
        self._hot_shown = bool(hot.any())
        if not self._hot_shown:
            self._log("world/map/hotspots", self._rr.Clear(recursive=False))
            return
        best = best_scores(voxels.scores[hot])
        self._log(
            "world/map/hotspots",
            self._rr.Points3D(
                voxels.centers_m[hot],
                colors=value_colors(best, 0.0, 1.0, "autumn"),
                radii=0.6 * semantic.config.voxel_size_m,
            ),
        )

    def _log_maps(self, fast: Any) -> None:
        rr = self._rr
        if fast.plans:  # a replay builds no occupancy map: it plans nothing
            occ = fast.occupancy
            self._log(
                "world/map/occupancy",
                rr.Points3D(
                    occ.occupied_centers(), colors=_GREY, radii=0.4 * occ.config.voxel_size_m
                ),
            )
        semantic = fast.hazard_map.map
        best = best_scores(semantic.entry_scores())
        self._log(
            "world/map/semantic",
            rr.Points3D(
                semantic.centers(),
                colors=value_colors(best, 0.0, 1.0),
                radii=0.5 * semantic.config.voxel_size_m,
            ),
        )

    # ------------------------------------------------------------------ the end
    def finish(self, summary: dict[str, Any]) -> None:
        """Log what is known at the end of the mission: the path and setpoints, the
        final maps and hazard instances, every event of the agent ``summary`` (with
        its cause voxels) and every learned field of the agent's library."""
        agent = self._agent
        if agent is None:  # nothing was flown
            return
        rr = self._rr
        self._at(self._t_last)
        self._log("world/trajectory", _strip(rr, np.stack(self._positions), _BLUE, 0.03))
        if self._setpoints:
            self._log("world/plan/setpoints", _strip(rr, np.stack(self._setpoints), _ORANGE, 0.015))
        fast = getattr(agent, "fast", None)
        tracks = [] if fast is None else list(fast.tracks)
        if fast is not None:
            self._log_maps(fast)
            for tr in tracks:
                self._log(
                    f"world/instances/{tr.track_id}",
                    rr.Points3D(tr.centers_m, colors=_RED if tr.seeded else _ORANGE, radii=0.06),
                )
        library = getattr(agent, "library", None)
        landed = self.log_events(summary.get("events", []), library)
        if library is not None:
            self.log_fields(library, tracks, landed)

    def log_events(self, events: list[dict[str, Any]], library: Any) -> dict[str, float]:
        """Each event record of an agent summary as two text lines (onset, offset) and
        its cause voxels (those of its ``entry_id`` in the danger ``library``, when its
        result landed there); returns {entry id: when its first event landed [s]}."""
        rr = self._rr
        landed: dict[str, float] = {}
        for k, ev in enumerate(events):
            i = int(ev.get("index", k))
            onset, end = event_lines(i, ev)
            self._at(ev["onset_s"])
            self._log("events", rr.TextLog(onset, level=rr.TextLogLevel.WARN))
            self._at(ev["offset_s"])
            self._log("events", rr.TextLog(end, level=rr.TextLogLevel.INFO))
            entry_id = ev.get("entry_id")
            if library is None or entry_id is None or entry_id not in library:
                continue
            t = float(ev.get("applied_at_s", ev["offset_s"]))
            landed[entry_id] = min(landed.get(entry_id, t), t)
            self._at(t)
            centers = library.get(entry_id).cause_centers_m
            self._log(f"world/causes/{i}", rr.Points3D(centers, colors=_RED, radii=0.08))
        return landed

    def log_fields(
        self, library: Any, tracks: Sequence[Any] = (), landed: dict[str, float] | None = None
    ) -> None:
        """Every entry's learned field of the danger ``library`` on its cause voxels (at
        ``landed[entry id]``, else the mission's start), and the field moved onto each
        re-identified (not seeded) hazard instance of ``tracks``, at its first sighting."""
        landed = {} if landed is None else landed
        ids = library.entry_ids
        t0 = self._t_first if self._t_first is not None else 0.0
        for k, entry in enumerate(library):
            if entry.field is None or len(entry.cause_centers_m) == 0:
                continue
            field = VoxelKernelField.from_params(entry.field, entry.cause_centers_m)
            self._at(landed.get(entry.entry_id, t0))
            self._log_field(f"world/fields/entry-{k}", field)
        for tr in tracks:
            if tr.seeded or tr.entry_index >= len(ids):
                continue
            entry = library.get(ids[tr.entry_index])
            if entry.field is None:
                continue
            self._at(tr.first_seen_s)
            field = VoxelKernelField.from_params(entry.field, tr.centers_m)
            self._log_field(f"world/fields/instance-{tr.track_id}", field)

    def _log_field(self, entity: str, field: Any) -> None:
        points, mu = field_cloud(field)
        lo, hi = (float(mu.min()), float(mu.max())) if mu.size else (0.0, 1.0)
        colors = value_colors(mu, lo, hi, "inferno")
        self._log(entity, self._rr.Points3D(points, colors=colors, radii=0.05))

    # ------------------------------------------------------------------ closing
    def close(self) -> None:
        """Flush and close the file (idempotent); what was logged stays readable."""
        if self.stream is not None:
            self.stream.flush()
            self.stream.disconnect()
            self.stream = None

    def __enter__(self) -> RerunRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _strip(
    rr: Any, points_m: NDArray[np.float64], color: tuple[int, int, int], radius: float
) -> Any:
    """One LineStrips3D through ``points_m`` (N, 3) [m]."""
    return rr.LineStrips3D([np.asarray(points_m, dtype=float)], colors=color, radii=radius)
