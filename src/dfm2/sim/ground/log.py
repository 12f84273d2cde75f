"""Per-step ground truth of a corridor episode and its result record."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from dfm2.sim.core.episode import EpisodeRecord, StepLog, last_time_s

if TYPE_CHECKING:
    from dfm2.monitor.buffer import Frame
    from dfm2.sim.ground.vo_model import PoseEstimator, VOMeasurement


@dataclass
class GroundEpisodeLog(StepLog):
    """Ground truth and estimator state at every step (lists; :meth:`arrays` stacks:
    t_s (T,), true_pose / est_pose (T, 3), command_vw (T, 2), the others (T,)).

    true_pose, est_pose: (x, y, yaw); cov_trace: Tr(Σ); inlier_ratio, n_matches,
    n_inliers, textured, aliasing, saturation: the last VO measurement (NaN before
    the first frame); vo_updated: 1.0 where a VO update was applied this step;
    command_vw: the applied (v, ω) command; clearance_m: robot centre to the nearest
    box; aliasing_id: the ambiguous surface with most pixels in view (−1 none);
    torch_index: the most saturating torch (−1 none).
    """

    t_s: list[float] = field(default_factory=list)
    true_pose: list[NDArray[np.float64]] = field(default_factory=list)
    est_pose: list[NDArray[np.float64]] = field(default_factory=list)
    cov_trace: list[float] = field(default_factory=list)
    inlier_ratio: list[float] = field(default_factory=list)
    n_matches: list[float] = field(default_factory=list)
    n_inliers: list[float] = field(default_factory=list)
    textured: list[float] = field(default_factory=list)
    aliasing: list[float] = field(default_factory=list)
    saturation: list[float] = field(default_factory=list)
    vo_updated: list[float] = field(default_factory=list)
    command_vw: list[NDArray[np.float64]] = field(default_factory=list)
    clearance_m: list[float] = field(default_factory=list)
    aliasing_id: list[int] = field(default_factory=list)
    torch_index: list[int] = field(default_factory=list)

    def append(
        self,
        t_s: float,
        true_pose: NDArray[np.float64],
        est_pose: NDArray[np.float64],
        estimator: PoseEstimator,
        vo: VOMeasurement | None,
        command_vw: NDArray[np.float64],
        clearance_m: float,
        frame: Frame | None,
    ) -> None:
        """Record one step."""
        nan = float("nan")
        self.t_s.append(float(t_s))
        self.true_pose.append(np.array(true_pose, dtype=float))
        self.est_pose.append(np.array(est_pose, dtype=float))
        self.cov_trace.append(estimator.cov_trace)
        self.inlier_ratio.append(nan if vo is None else vo.inlier_ratio)
        self.n_matches.append(nan if vo is None else float(vo.n_matches))
        self.n_inliers.append(nan if vo is None else float(vo.n_inliers))
        self.textured.append(nan if vo is None else vo.textured)
        self.aliasing.append(nan if vo is None else vo.aliasing)
        self.saturation.append(nan if vo is None else vo.saturation)
        self.vo_updated.append(float(estimator.updated))
        self.command_vw.append(np.array(command_vw, dtype=float))
        self.clearance_m.append(float(clearance_m))
        px = {} if vo is None else vo.aliasing_pixels
        self.aliasing_id.append(int(max(px, key=px.get)) if px else -1)
        sat = np.zeros(0) if vo is None else vo.per_torch
        self.torch_index.append(int(np.argmax(sat)) if sat.size and sat.max() > 0 else -1)


@dataclass(frozen=True)
class GroundEpisodeResult(EpisodeRecord):
    """How a corridor episode ended: outcome, duration [s], true path length [m],
    crash label, minimum clearance [m], final true distance to the goal [m], largest
    estimate error [m], mean inlier ratio and mean Tr(Σ) over the episode."""

    outcome: str  # "goal", "lost", "crash", "timeout"
    duration_s: float
    path_length_m: float
    crash_label: str | None
    min_clearance_m: float
    goal_error_m: float
    max_pose_error_m: float
    mean_inlier_ratio: float
    mean_cov_trace: float
    scenario: str

    @classmethod
    def from_log(
        cls,
        log: GroundEpisodeLog,
        outcome: str,
        crash_label: str | None,
        scenario: str,
        goal_xy_m: NDArray[np.float64],
    ) -> GroundEpisodeResult:
        """Summarise a finished log (goal (2,) [m] for the final goal error)."""
        a = log.arrays()
        true, est = a["true_pose"].reshape(-1, 3), a["est_pose"].reshape(-1, 3)
        steps = np.linalg.norm(np.diff(true[:, :2], axis=0), axis=1)
        err = np.linalg.norm(true[:, :2] - est[:, :2], axis=1)
        ratio = a["inlier_ratio"][np.isfinite(a["inlier_ratio"])]
        return cls(
            outcome=outcome,
            duration_s=last_time_s(a["t_s"]),
            path_length_m=float(steps.sum()),
            crash_label=crash_label,
            min_clearance_m=float(a["clearance_m"].min()) if len(true) else float("inf"),
            goal_error_m=float(np.linalg.norm(true[-1, :2] - np.asarray(goal_xy_m)))
            if len(true)
            else float("nan"),
            max_pose_error_m=float(err.max()) if len(err) else 0.0,
            mean_inlier_ratio=float(ratio.mean()) if ratio.size else float("nan"),
            mean_cov_trace=float(a["cov_trace"].mean()) if len(true) else float("nan"),
            scenario=scenario,
        )
