"""Adversity events: what the detector hands to the slow loop (paper §IV-B)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray


def _read_only(arr: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
    if arr is None:
        return None
    out = np.array(arr, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class BreachSamples:
    """The signal samples of one event, read-only, all finite.

    Attributes
    ----------
    t_s: (M,) sample times [s], strictly increasing.
    nu: (M,) signal values (signal units).
    x_obs: (M, 3) observed positions [m, world frame], or None if not given.
    x_ref: (M, 3) reference positions [m, world frame], or None if not given.
    """

    t_s: NDArray[np.float64]
    nu: NDArray[np.float64]
    x_obs: NDArray[np.float64] | None = None
    x_ref: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        for key in ("t_s", "nu", "x_obs", "x_ref"):
            object.__setattr__(self, key, _read_only(getattr(self, key)))

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def to_dict(self) -> dict[str, Any]:
        """Plain lists (None for absent positions)."""
        return {
            "t_s": self.t_s.tolist(),
            "nu": self.nu.tolist(),
            "x_obs": None if self.x_obs is None else self.x_obs.tolist(),
            "x_ref": None if self.x_ref is None else self.x_ref.tolist(),
        }


@dataclass(frozen=True, eq=False)
class AdversityEvent:
    """One detected adversity: a breach of θ with its onset, offset and samples.

    The event covers the half-open interval [onset_s, offset_s): ``onset_s`` is
    the time of the first sample with ν > θ_on, ``offset_s`` the time of the
    first sample with ν < θ_off after it (a(t) falls back to 0), and
    ``samples`` holds every sample in between — for a merged event including
    the quiet samples of the gap(s).  A ``truncated`` event was still open when
    the stream ended; its ``offset_s`` is the last sample time and ``samples``
    include that last sample.

    Attributes
    ----------
    onset_s, offset_s: event start / end [s].
    peak_nu: largest ν in the event (signal units).
    peak_t_s: time of the (first) largest ν [s].
    samples: the event's :class:`BreachSamples`.
    threshold: θ_on the event was detected with (signal units).
    truncated: True if the stream ended before ν fell below θ_off.
    """

    onset_s: float
    offset_s: float
    peak_nu: float
    peak_t_s: float
    samples: BreachSamples
    threshold: float
    truncated: bool = False

    @property
    def duration_s(self) -> float:
        """offset_s − onset_s [s]."""
        return self.offset_s - self.onset_s

    def to_dict(self, *, include_samples: bool = True) -> dict[str, Any]:
        """Plain JSON-serialisable dict."""
        out: dict[str, Any] = {
            "onset_s": float(self.onset_s),
            "offset_s": float(self.offset_s),
            "duration_s": float(self.duration_s),
            "peak_nu": float(self.peak_nu),
            "peak_t_s": float(self.peak_t_s),
            "threshold": float(self.threshold),
            "truncated": bool(self.truncated),
        }
        if include_samples:
            out["samples"] = self.samples.to_dict()
        return out


def make_event(
    t_s: NDArray[np.float64],
    nu: NDArray[np.float64],
    x_obs: NDArray[np.float64] | None,
    x_ref: NDArray[np.float64] | None,
    *,
    onset_s: float,
    offset_s: float,
    threshold: float,
    truncated: bool,
) -> AdversityEvent:
    """Build an event from its sample arrays (M,), (M,), (M, 3)|None, (M, 3)|None; M ≥ 1."""
    peak = int(np.argmax(nu))
    return AdversityEvent(
        onset_s=float(onset_s),
        offset_s=float(offset_s),
        peak_nu=float(nu[peak]),
        peak_t_s=float(t_s[peak]),
        samples=BreachSamples(t_s=t_s, nu=nu, x_obs=x_obs, x_ref=x_ref),
        threshold=float(threshold),
        truncated=bool(truncated),
    )
