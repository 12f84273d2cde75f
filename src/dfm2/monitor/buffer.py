"""Bounded ring buffer of multimodal frames kept around adversity events (paper §IV-B).

The fast loop pushes every frame (RGB, depth, intrinsics, camera pose); when
the detector reports an event the slow loop asks for the frames around it with
:meth:`FrameRingBuffer.frames_for_event`.

Memory bound: the buffer holds at most ``max_frames`` frames *and* at most
``max_bytes`` bytes of array data (:attr:`Frame.nbytes`: rgb + depth +
K + pose).  Before a frame is stored, the oldest frames are evicted until both
bounds hold with it; a single frame larger than ``max_bytes`` is refused.

Stored frames are copies whose arrays are read-only (``flags.writeable`` is
False), so neither the caller mutating its arrays after ``push`` nor later
pushes can change a frame handed out by the buffer.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from itertools import islice
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import all_close, check_positive, check_rgb, check_rigid_transform


@dataclass(frozen=True, eq=False)
class Frame:
    """One synchronised multimodal observation.

    Attributes
    ----------
    t_s: capture time [s].
    rgb: (H, W, 3) uint8 colour image.
    depth_m: (H, W) float32 depth along the optical axis [m]; NaN / +inf / 0 mark
        missing returns, negative values are invalid.
    K: (3, 3) pinhole intrinsics [px] (fx, fy > 0, last row [0, 0, 1]).
    T_world_cam: (4, 4) camera-to-world pose, camera frame OpenCV RDF
        (x right, y down, z forward), world frame ENU [m].

    What a robot's camera gives and nothing more: a simulator's per-pixel instance
    ids stay in the simulator (:class:`dfm2.sim.core.truth.SceneTruth`, by ``t_s``).
    """

    t_s: float
    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    K: NDArray[np.float64]
    T_world_cam: NDArray[np.float64]

    @property
    def nbytes(self) -> int:
        """Bytes of array data held by the frame."""
        arrays = (self.rgb, self.depth_m, self.K, self.T_world_cam)
        return int(sum(np.asarray(a).nbytes for a in arrays))


class _HasInterval(Protocol):
    onset_s: float
    offset_s: float


@dataclass(frozen=True)
class BufferConfig:
    """Bounds of :class:`FrameRingBuffer`.

    Attributes
    ----------
    max_frames: most frames kept (≥ 1); default 300 = 10 s at 30 Hz.
    max_bytes: most bytes of frame arrays kept (≥ 1); default 512 MiB.
    rotation_atol: tolerance on RᵀR = I and det R = 1 when checking poses.
    """

    max_frames: int = 300
    max_bytes: int = 512 * 1024**2
    rotation_atol: float = 1e-4

    def __post_init__(self) -> None:
        for key in ("max_frames", "max_bytes"):
            value = getattr(self, key)
            if int(value) != value or value < 1:
                raise ValueError(f"{key}: must be an integer >= 1, got {value!r}")
        check_positive(self.rotation_atol, "rotation_atol")


_K_LAST_ROW = np.array([0.0, 0.0, 1.0])
_K_LAST_ROW.setflags(write=False)


def _frozen(value: object, dtype: type) -> np.ndarray:
    arr = np.array(value, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


def _validated(frame: Frame, atol: float) -> Frame:
    """Validated read-only copy of ``frame``; raises ``ValueError`` naming the bad field."""
    if not isinstance(frame, Frame):
        raise ValueError(f"frame: expected a Frame, got {type(frame).__name__}")
    try:
        t = float(frame.t_s) if np.ndim(frame.t_s) == 0 else np.nan
    except (TypeError, ValueError):
        t = np.nan
    if not np.isfinite(t):
        raise ValueError(f"frame.t_s: must be a finite scalar, got {frame.t_s!r}")
    rgb = check_rgb(frame.rgb, "frame.rgb")
    hw = rgb.shape[:2]
    depth = np.asarray(frame.depth_m)
    if not np.issubdtype(depth.dtype, np.floating) or depth.shape != hw:
        raise ValueError(f"frame.depth_m: expected {hw} float, got {depth.shape} {depth.dtype}")
    if np.any(depth < 0):
        raise ValueError("frame.depth_m: contains negative depths")
    K = np.asarray(frame.K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ValueError(f"frame.K: expected finite (3, 3) intrinsics, got shape {K.shape}")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not all_close(K[2], _K_LAST_ROW):
        raise ValueError("frame.K: needs fx, fy > 0 and last row [0, 0, 1]")
    T = np.asarray(frame.T_world_cam, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"frame.T_world_cam: expected finite (4, 4) pose, got shape {T.shape}")
    check_rigid_transform(T, "frame.T_world_cam", atol)
    return Frame(
        t_s=t,
        rgb=_frozen(rgb, np.uint8),
        depth_m=_frozen(depth, np.float32),
        K=_frozen(K, np.float64),
        T_world_cam=_frozen(T, np.float64),
    )


class FrameRingBuffer:
    """Most recent frames, bounded by count and bytes; oldest evicted first."""

    def __init__(self, config: BufferConfig | None = None) -> None:
        self.config = BufferConfig() if config is None else config
        self._frames: deque[Frame] = deque()
        self._nbytes = 0

    def __len__(self) -> int:
        return len(self._frames)

    @property
    def nbytes(self) -> int:
        """Bytes of array data currently held (≤ ``config.max_bytes``)."""
        return self._nbytes

    @property
    def frames(self) -> list[Frame]:
        """All held frames, oldest first."""
        return list(self._frames)

    def push(self, frame: Frame) -> None:
        """Validate, copy (read-only) and store ``frame``, evicting the oldest frames as needed.

        Raises ``ValueError`` naming the bad field (``frame.rgb``, ``frame.depth_m``,
        ``frame.K``, ``frame.T_world_cam``, ``frame.t_s``), if
        ``t_s`` is not later than the newest held frame, or if the frame alone
        exceeds ``max_bytes``.
        """
        stored = _validated(frame, self.config.rotation_atol)
        if self._frames and not stored.t_s > self._frames[-1].t_s:
            raise ValueError(
                f"frame.t_s: must be later than the newest frame ({self._frames[-1].t_s!r}), "
                f"got {stored.t_s!r}"
            )
        size = stored.nbytes
        if size > self.config.max_bytes:
            raise ValueError(f"frame: {size} bytes exceeds max_bytes={self.config.max_bytes}")
        while self._frames and (
            len(self._frames) + 1 > self.config.max_frames
            or self._nbytes + size > self.config.max_bytes
        ):
            self._nbytes -= self._frames.popleft().nbytes
        self._frames.append(stored)
        self._nbytes += size

    def clear(self) -> None:
        """Drop every frame."""
        self._frames.clear()
        self._nbytes = 0

    def frames_between(self, t0_s: float, t1_s: float) -> list[Frame]:
        """Held frames with t0_s ≤ t_s ≤ t1_s [s], oldest first."""
        t0, t1 = float(t0_s), float(t1_s)
        if not np.isfinite(t0):
            raise ValueError(f"t0_s: must be finite, got {t0_s!r}")
        if not np.isfinite(t1) or t1 < t0:
            raise ValueError(f"t1_s: must be finite and >= t0_s={t0!r}, got {t1_s!r}")
        times = np.fromiter((f.t_s for f in self._frames), dtype=np.float64, count=len(self))
        lo = int(np.searchsorted(times, t0, side="left"))
        hi = int(np.searchsorted(times, t1, side="right"))
        return list(islice(self._frames, lo, hi))

    def frames_for_event(
        self, event: _HasInterval, pre_onset_s: float = 1.0, post_offset_s: float = 0.5
    ) -> list[Frame]:
        """Frames from ``pre_onset_s`` before the event's onset to ``post_offset_s`` after
        its offset [s] (any object with ``onset_s`` / ``offset_s``, e.g. an AdversityEvent)."""
        pre = check_positive(pre_onset_s, "pre_onset_s", allow_zero=True)
        post = check_positive(post_offset_s, "post_offset_s", allow_zero=True)
        return self.frames_between(event.onset_s - pre, event.offset_s + post)
