"""Breach detector: a(t) = 1[ν > θ] with hysteresis, onset/offset and merging (§III-A, §IV-B).

Rule, applied identically by the streaming (:meth:`BreachDetector.update`) and
batch (:meth:`BreachDetector.detect`) paths:

1. **Hysteresis.** a(t) switches on at the first sample with ν > θ_on = θ and
   off at the first later sample with ν < θ_off = hysteresis_ratio·θ.  Each
   on-period is a *breach* [onset, offset), offset being the switching-off
   sample's time.
2. **Minimum duration.** A breach with offset − onset < ``min_duration_s`` is
   discarded (it can neither form an event nor bridge two others).
3. **Merging.** Consecutive surviving breaches whose gap (next onset − previous
   offset) is < ``merge_gap_s`` become one event spanning the first onset to
   the last offset, gap samples included.

Filtering before merging means isolated noise spikes never count, while a real
event that dips below θ_off briefly is still reported once.

Streaming latency: an event is final — and returned by ``update`` — only once
``merge_gap_s`` has passed after its offset with no new breach starting, or at
:meth:`BreachDetector.flush`.  A breach still on at the end of a stream is
closed by ``flush`` at the last sample time with ``truncated=True`` (the
minimum-duration rule applies to it too).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dfm2._checks import as_float_array, as_points, check_positive, check_same_length
from dfm2.monitor.calibration import Calibration
from dfm2.monitor.events import AdversityEvent, make_event


@dataclass(frozen=True)
class DetectorConfig:
    """Parameters of :class:`BreachDetector` (see module docstring for the rule).

    Attributes
    ----------
    threshold: θ (> 0, signal units), or a :class:`Calibration` whose threshold is used.
    hysteresis_ratio: θ_off / θ_on, in (0, 1].
    min_duration_s: breaches shorter than this are discarded [s], ≥ 0.
    merge_gap_s: breaches closer than this are merged [s], ≥ 0.
    """

    threshold: float | Calibration
    hysteresis_ratio: float = 0.8
    min_duration_s: float = 0.3
    merge_gap_s: float = 0.5

    def __post_init__(self) -> None:
        value = self.threshold.threshold if isinstance(self.threshold, Calibration) else None
        check_positive(self.threshold if value is None else value, "threshold")
        ratio = float(self.hysteresis_ratio)
        if not (np.isfinite(ratio) and 0.0 < ratio <= 1.0):
            raise ValueError(f"hysteresis_ratio: must be in (0, 1], got {self.hysteresis_ratio!r}")
        check_positive(self.min_duration_s, "min_duration_s", allow_zero=True)
        check_positive(self.merge_gap_s, "merge_gap_s", allow_zero=True)

    @property
    def theta_on(self) -> float:
        """θ_on = θ: an event opens when ν > θ_on."""
        thr = self.threshold
        return float(thr.threshold if isinstance(thr, Calibration) else thr)

    @property
    def theta_off(self) -> float:
        """θ_off = hysteresis_ratio · θ: an open breach closes when ν < θ_off."""
        return self.hysteresis_ratio * self.theta_on

    def to_dict(self) -> dict[str, Any]:
        """Resolved, JSON-serialisable config (the calibration, if any, under ``calibration``)."""
        out: dict[str, Any] = {
            "threshold": self.theta_on,
            "theta_off": self.theta_off,
            "hysteresis_ratio": float(self.hysteresis_ratio),
            "min_duration_s": float(self.min_duration_s),
            "merge_gap_s": float(self.merge_gap_s),
        }
        if isinstance(self.threshold, Calibration):
            out["calibration"] = self.threshold.to_dict()
        return out


@dataclass
class _Pending:
    """A closed, kept (possibly merged) event that may still merge with the next breach."""

    onset_s: float
    offset_s: float
    end: int  # samples of the event are buf[:end]


_Sample = tuple[float, float, NDArray[np.float64] | None, NDArray[np.float64] | None]


def _scalar(value: float, name: str) -> float:
    if np.ndim(value) != 0:
        raise ValueError(f"{name}: expected a scalar, got shape {np.shape(value)}")
    return float(as_float_array(value, name))


def _position(value: ArrayLike, name: str) -> NDArray[np.float64]:
    pts = as_points(value, name)
    if pts.shape[0] != 1:
        raise ValueError(f"{name}: expected one (3,) position, got shape {np.shape(value)}")
    return pts[0]


class BreachDetector:
    """Turns a stream of ν samples into :class:`AdversityEvent` s.

    Streaming: call :meth:`update` once per sample, then :meth:`flush` at the
    end of the stream.  Batch: :meth:`detect` on whole arrays, which gives the
    same events as streaming them and does not touch the streaming state.
    """

    def __init__(self, config: DetectorConfig) -> None:
        if not isinstance(config, DetectorConfig):
            raise ValueError(f"config: expected a DetectorConfig, got {type(config).__name__}")
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the stream: no open event, no previous timestamp."""
        self._active = False
        self._last_t: float | None = None
        self._has_pos: tuple[bool, bool] | None = None
        self._breach_onset = 0.0
        self._breach_start = 0
        self._pending: _Pending | None = None
        # Samples that may still belong to an event: (t_s, nu, x_obs | None, x_ref | None).
        self._buf: list[_Sample] = []

    @property
    def active(self) -> bool:
        """a(t) after the last sample (hysteresis state; a breach may still be too short)."""
        return self._active

    @property
    def open_event(self) -> AdversityEvent | None:
        """Snapshot of the event in progress, or None.

        While a(t) = 1 it spans from its (possibly merged) onset to the latest
        sample, with ``truncated=True``; after a(t) fell back it is the closed
        event still waiting ``merge_gap_s`` for a possible merge.
        """
        if self._active:
            start = 0 if self._pending is not None else self._breach_start
            onset = self._pending.onset_s if self._pending is not None else self._breach_onset
            return self._build(start, len(self._buf), onset, float(self._last_t), True)
        if self._pending is not None:
            p = self._pending
            return self._build(0, p.end, p.onset_s, p.offset_s, False)
        return None

    def update(
        self,
        t_s: float,
        nu: float,
        x_obs: ArrayLike | None = None,
        x_ref: ArrayLike | None = None,
    ) -> list[AdversityEvent]:
        """Feed one sample; return the events that became final with it (usually none).

        ``t_s`` [s] must be strictly greater than the previous sample's; ``nu``
        finite; ``x_obs`` / ``x_ref`` optional (3,) positions [m, world frame],
        each given for every sample of the stream or for none.
        """
        t = _scalar(t_s, "t_s")
        if self._last_t is not None and not t > self._last_t:
            raise ValueError(f"t_s: must be strictly increasing, got {t!r} after {self._last_t!r}")
        v = _scalar(nu, "nu")
        has_pos = (x_obs is not None, x_ref is not None)
        if self._has_pos is not None and has_pos != self._has_pos:
            bad = "x_obs" if has_pos[0] != self._has_pos[0] else "x_ref"
            raise ValueError(f"{bad}: must be given for every sample of a stream or for none")
        xo = None if x_obs is None else _position(x_obs, "x_obs")
        xr = None if x_ref is None else _position(x_ref, "x_ref")
        self._has_pos = has_pos
        self._last_t = t

        cfg = self.config
        emitted: list[AdversityEvent] = []
        p = self._pending
        if p is not None and not self._active and t - p.offset_s >= cfg.merge_gap_s:
            emitted.append(self._build(0, p.end, p.onset_s, p.offset_s, False))
            self._pending = None
            self._buf.clear()
        starting = not self._active and v > cfg.theta_on
        if self._active or starting or self._pending is not None:
            self._buf.append((t, v, xo, xr))
        if starting:
            self._active = True
            self._breach_onset = t
            self._breach_start = len(self._buf) - 1
        elif self._active and v < cfg.theta_off:
            self._active = False
            close = len(self._buf) - 1
            if t - self._breach_onset >= cfg.min_duration_s:
                if self._pending is not None:
                    self._pending.offset_s = t
                    self._pending.end = close
                else:
                    self._pending = _Pending(self._breach_onset, t, close)
            elif self._pending is None:
                self._buf.clear()
        return emitted

    def flush(self) -> list[AdversityEvent]:
        """End the stream: return the events still pending or open, then :meth:`reset`."""
        cfg = self.config
        events: list[AdversityEvent] = []
        p = self._pending
        if self._active and self._last_t - self._breach_onset >= cfg.min_duration_s:
            start = 0 if p is not None else self._breach_start
            onset = p.onset_s if p is not None else self._breach_onset
            events.append(self._build(start, len(self._buf), onset, self._last_t, True))
        elif p is not None:
            events.append(self._build(0, p.end, p.onset_s, p.offset_s, False))
        self.reset()
        return events

    finalize = flush

    def detect(
        self,
        t_s: ArrayLike,
        nu: ArrayLike,
        x_obs: ArrayLike | None = None,
        x_ref: ArrayLike | None = None,
    ) -> list[AdversityEvent]:
        """Events in a whole recording: times (N,) [s], ν (N,), optional positions (N, 3) [m].

        Same result as streaming the samples through :meth:`update` and then
        :meth:`flush` on a fresh detector.
        """
        t = as_float_array(t_s, "t_s", ndim=1)
        v = as_float_array(nu, "nu", ndim=1)
        check_same_length(t, "t_s", v, "nu")
        n = t.shape[0]
        if n > 1 and np.any(np.diff(t) <= 0):
            first = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise ValueError(f"t_s: must be strictly increasing (sample {first} is not)")
        pos: list[NDArray[np.float64] | None] = []
        for arr, name in ((x_obs, "x_obs"), (x_ref, "x_ref")):
            pts = None if arr is None else as_points(arr, name, min_rows=0)
            if pts is not None:
                check_same_length(t, "t_s", pts, name)
            pos.append(pts)
        if n == 0:
            return []
        cfg = self.config
        idx = np.arange(n)
        last_on = np.maximum.accumulate(np.where(v > cfg.theta_on, idx, -1))
        last_off = np.maximum.accumulate(np.where(v < cfg.theta_off, idx, -1))
        edges = np.diff((last_on > last_off).astype(np.int8), prepend=0, append=0)
        starts = np.flatnonzero(edges == 1)
        stops = np.flatnonzero(edges == -1)  # first inactive sample; n if still on at the end
        truncated = stops == n
        t_stop = np.where(truncated, t[-1], t[np.minimum(stops, n - 1)])
        keep = t_stop - t[starts] >= cfg.min_duration_s
        starts, stops, truncated, t_stop = starts[keep], stops[keep], truncated[keep], t_stop[keep]
        if starts.size == 0:
            return []
        new_group = np.concatenate([[True], t[starts[1:]] - t_stop[:-1] >= cfg.merge_gap_s])
        firsts = np.flatnonzero(new_group)
        lasts = np.append(firsts[1:] - 1, starts.size - 1)
        events = []
        for g0, g1 in zip(firsts, lasts, strict=True):
            i0, i1 = starts[g0], stops[g1]
            sl = slice(i0, i1)
            events.append(
                make_event(
                    t[sl],
                    v[sl],
                    None if pos[0] is None else pos[0][sl],
                    None if pos[1] is None else pos[1][sl],
                    onset_s=t[i0],
                    offset_s=t_stop[g1],
                    threshold=cfg.theta_on,
                    truncated=bool(truncated[g1]),
                )
            )
        return events

    def _build(
        self, start: int, end: int, onset_s: float, offset_s: float, truncated: bool
    ) -> AdversityEvent:
        t_s, nu, xo, xr = zip(*self._buf[start:end], strict=True)
        has_obs, has_ref = self._has_pos or (False, False)
        return make_event(
            np.array(t_s),
            np.array(nu),
            np.array(xo) if has_obs else None,
            np.array(xr) if has_ref else None,
            onset_s=onset_s,
            offset_s=offset_s,
            threshold=self.config.theta_on,
            truncated=truncated,
        )
