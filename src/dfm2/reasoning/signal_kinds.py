"""How the reasoning stages read each monitored signal, registered by kind name.

The monitor's signals (:func:`dfm2.monitor.make_signal`) say how ν is computed;
this registry says what it *means* to a narrator and to the offline reasoner:

* ``words``, ``unit`` — how the narrative names it;
* ``displaces`` — ν is a push away from the plan (tracking error): the narrative
  tells the drift, and the offline reasoner looks for the cause up-drift of the
  robot. Otherwise ν is an estimation-quality signal (the pose covariance): the
  narrative tells how far it rose over its baseline, and the cause is sought in
  front of the camera;
* ``mechanism_phrases`` — what kinds of things cause it (the offline reasoner's
  mechanism prior compares each candidate's label with these).

A new signal registers its kind with :func:`register_signal_kind`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SignalKind:
    """One signal kind's meaning (module docstring)."""

    name: str
    words: str
    unit: str
    displaces: bool
    mechanism_phrases: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"name: must be a non-empty string, got {self.name!r}")
        object.__setattr__(self, "mechanism_phrases", tuple(self.mechanism_phrases))


SIGNAL_KINDS: dict[str, SignalKind] = {}


def register_signal_kind(kind: SignalKind, *, overwrite: bool = False) -> None:
    """Add ``kind`` under ``kind.name``; refuses to replace one unless ``overwrite``."""
    if not isinstance(kind, SignalKind):
        raise ValueError(f"kind: expected a SignalKind, got {type(kind).__name__}")
    if kind.name in SIGNAL_KINDS and not overwrite:
        raise ValueError(f"signal_kind: {kind.name!r} is already registered (pass overwrite=True)")
    SIGNAL_KINDS[kind.name] = kind


def signal_kind(name: str) -> SignalKind:
    """The registered kind ``name``; an unknown one is refused listing the known."""
    if name not in SIGNAL_KINDS:
        raise ValueError(f"signal_kind: unknown {name!r}; known: {sorted(SIGNAL_KINDS)}")
    return SIGNAL_KINDS[name]


register_signal_kind(
    SignalKind(
        "tracking_error",
        "tracking error",
        "m",
        displaces=True,
        mechanism_phrases=(
            "a fan blowing strong wind",
            "an air vent blowing air",
            "an open window letting in gusts of wind",
            "an open door letting in a draught of wind",
            "a machine that pushes air",
        ),
    )
)
register_signal_kind(
    SignalKind(
        "cov_trace",
        "pose uncertainty (trace of the pose covariance)",
        "m²",
        displaces=False,
        mechanism_phrases=(
            "a blank textureless white surface",
            "a plain black sheet with no texture",
            "a shiny reflective surface",
            "a bright light shining into the camera",
            "a torch or flashlight shining into the camera",
        ),
    )
)
