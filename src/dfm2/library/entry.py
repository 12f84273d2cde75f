"""One entry of the danger library Ω_t (§IV-A, §IV-D).

An entry ties together *what* hurt the robot (the cause's description and its
embedding e of Eq. 2, in one encoder's feature space), *which signal* showed it
(tracking error, covariance trace, ...), and *where and how strongly* it disturbs
that signal (the fitted field parameters (A, b, ℓxy, ℓz) with their cause voxels V).
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import time
import uuid
from dataclasses import dataclass
from dataclasses import field as dc_field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import as_float_array
from dfm2.disturbance.base import FieldParams

# |‖e‖ − 1| below this counts as already unit length: the float32 values are kept
# bit-for-bit, so re-normalising on load (SQLite, JSON) never drifts an embedding.
_UNIT_NORM_TOL = 1e-5

_REQUIRED_KEYS = (
    "entry_id",
    "description",
    "embedding",
    "encoder_id",
    "signal_kind",
    "created_at_s",
    "updated_at_s",
)
_OPTIONAL_KEYS = ("field", "cause_centers_m", "encounter_count", "label", "metadata")
_FIELD_KEYS = tuple(f.name for f in dataclasses.fields(FieldParams))

# Timestamps are unix seconds from 1970-01-01 to 9999-12-31T23:59:59Z (the last
# second a datetime can show, so every stored time can be printed).
_MAX_UNIX_S = 253_402_300_799.0


def _numbers_only(value: Any, name: str) -> None:
    """Refuse anything but a number or (nested) lists of numbers: ``np.asarray`` would
    quietly read ``"1.5"`` as 1.5 and ``true`` as 1.0."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise ValueError(f"{name}: must hold numbers, got an array of dtype {value.dtype}")
        return
    pending = [value]
    while pending:
        item = pending.pop()
        if isinstance(item, list | tuple):
            pending.extend(item)
        elif isinstance(item, bool) or not isinstance(item, numbers.Real):
            raise ValueError(f"{name}: must hold numbers only, got {item!r}")


def _unknown_keys(data: dict[str, Any], known: tuple[str, ...], what: str) -> None:
    unknown = sorted(str(k) for k in data if k not in known)
    if unknown:
        raise ValueError(
            f"{unknown[0]}: unknown key in {what} (unknown: {unknown}; known: {list(known)})"
        )


def _field_params(data: Any) -> FieldParams:
    """:meth:`FieldParams.from_dict` after refusing unknown keys and non-numbers."""
    if not isinstance(data, dict):
        raise ValueError(f"field: expected a dict or null, got {type(data).__name__}")
    try:
        _unknown_keys(data, _FIELD_KEYS, "field params")
        for key, value in data.items():
            if key != "config":
                _numbers_only(value, key)
                as_float_array(value, key)  # finite
        n = data.get("n_samples")
        if isinstance(n, float) or (isinstance(n, int) and n < 0):
            raise ValueError(f"n_samples: must be an int >= 0, got {n!r}")
        if not isinstance(data.get("config", {}), dict):
            raise ValueError(f"config: must be a dict, got {type(data['config']).__name__}")
        return FieldParams.from_dict(data)
    except ValueError as exc:
        raise ValueError(f"field: {exc}") from None


def _normalised_embedding(value: Any) -> NDArray[np.float32]:
    _numbers_only(value, "embedding")
    arr = as_float_array(value, "embedding", ndim=1, min_rows=1)
    peak = float(np.max(np.abs(arr)))
    if peak == 0.0:
        raise ValueError("embedding: must have a non-zero norm, got 0.0")
    if peak > 2.0:  # not near unit norm, and maybe past float32: scale before casting
        arr = arr / peak
    emb32 = arr.astype(np.float32)
    norm = float(np.linalg.norm(emb32.astype(np.float64)))
    if abs(norm - 1.0) > _UNIT_NORM_TOL:
        scaled = arr / float(np.max(np.abs(arr)))  # in [-1, 1]: the norm cannot overflow
        emb32 = (scaled / float(np.linalg.norm(scaled))).astype(np.float32)
    return emb32


def _centers(value: Any) -> NDArray[np.float64]:
    _numbers_only(value, "cause_centers_m")
    arr = as_float_array(value, "cause_centers_m")
    if arr.size == 0:
        return np.empty((0, 3), dtype=np.float64)
    return as_float_array(arr, "cause_centers_m", ndim=2, last_dim=3)


def _nonempty_str(value: Any, name: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"{name}: must be a non-empty string, got {value!r}")
    return value


def _unix_time(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name}: must be a number of unix seconds, got {value!r}")
    t = float(value)
    if not math.isfinite(t):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    if not 0.0 <= t <= _MAX_UNIX_S:
        raise ValueError(
            f"{name}: {t!r} s is outside 1970-01-01 … 9999-12-31 (0 … {_MAX_UNIX_S:.0f} unix s)"
        )
    return t


@dataclass(eq=False, kw_only=True)
class DangerEntry:
    """A remembered adversity: cause embedding, signal and disturbance field.

    Attributes
    ----------
    entry_id: unique id (uuid4 hex by default).
    description: the cause as text, e.g. ``"industrial floor fan"``.
    embedding: (D,) float32 cause embedding e (Eq. 2); L2-normalised on construction.
    encoder_id: the feature space ``embedding`` lives in, e.g. ``"sim-labels/minilm-l6"``.
    signal_kind: the operational signal ν it disturbs, e.g. ``"tracking_error"``.
    field: fitted disturbance field (A, b, ℓxy, ℓz, posterior), or ``None`` if not fitted.
    cause_centers_m: (V, 3) float64 cause-voxel centres c_j [m, world frame ENU];
        (0, 3) when none. They belong to ``field``: the field is defined on them.
    created_at_s, updated_at_s: unix wall-clock seconds; ``updated_at_s`` defaults to
        ``created_at_s``.
    encounter_count: how many anomaly events this entry explains (>= 1).
    label: optional class label (e.g. the simulator's ground-truth class).
    metadata: JSON-serialisable dict of anything else.

    Arrays are copied and made read-only, so an entry cannot change under the
    library's feet; build a changed entry with ``dataclasses.replace``.
    """

    entry_id: str = dc_field(default_factory=lambda: uuid.uuid4().hex)
    description: str
    embedding: NDArray[np.float32]
    encoder_id: str
    signal_kind: str
    field: FieldParams | None = None
    cause_centers_m: NDArray[np.float64] = dc_field(
        default_factory=lambda: np.empty((0, 3), dtype=np.float64)
    )
    created_at_s: float = dc_field(default_factory=time.time)
    updated_at_s: float | None = None
    encounter_count: int = 1
    label: str | None = None
    metadata: dict[str, Any] = dc_field(default_factory=dict)

    def __post_init__(self) -> None:
        self.entry_id = _nonempty_str(self.entry_id, "entry_id")
        if not isinstance(self.description, str):
            raise ValueError(f"description: must be a string, got {self.description!r}")
        self.encoder_id = _nonempty_str(self.encoder_id, "encoder_id")
        self.signal_kind = _nonempty_str(self.signal_kind, "signal_kind")
        emb = _normalised_embedding(self.embedding)
        emb.flags.writeable = False
        self.embedding = emb
        centers = np.array(_centers(self.cause_centers_m), dtype=np.float64, copy=True)
        centers.flags.writeable = False
        self.cause_centers_m = centers
        if self.field is not None and not isinstance(self.field, FieldParams):
            raise ValueError(f"field: expected FieldParams or None, got {type(self.field)}")
        self.created_at_s = _unix_time(self.created_at_s, "created_at_s")
        if self.updated_at_s is None:
            self.updated_at_s = self.created_at_s
        self.updated_at_s = _unix_time(self.updated_at_s, "updated_at_s")
        if isinstance(self.encounter_count, bool) or not isinstance(
            self.encounter_count, int | np.integer
        ):
            raise ValueError(f"encounter_count: must be an int, got {self.encounter_count!r}")
        self.encounter_count = int(self.encounter_count)
        if self.encounter_count < 1:
            raise ValueError(f"encounter_count: must be >= 1, got {self.encounter_count}")
        if self.label is not None and not isinstance(self.label, str):
            raise ValueError(f"label: must be a string or None, got {self.label!r}")
        if not isinstance(self.metadata, dict):
            raise ValueError(f"metadata: must be a dict, got {type(self.metadata).__name__}")
        try:
            self.metadata = json.loads(json.dumps(self.metadata, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"metadata: must be JSON-serialisable ({exc})") from None

    @property
    def embedding_dim(self) -> int:
        """D, the embedding's length."""
        return int(self.embedding.shape[0])

    @property
    def n_voxels(self) -> int:
        """V, the number of cause voxels."""
        return int(self.cause_centers_m.shape[0])

    def __eq__(self, other: object) -> bool:
        """Exact equality: arrays compared bit-for-bit (dtype, shape and values)."""
        if not isinstance(other, DangerEntry):
            return NotImplemented
        return (
            self.entry_id == other.entry_id
            and self.description == other.description
            and self.encoder_id == other.encoder_id
            and self.signal_kind == other.signal_kind
            and self.field == other.field
            and self.created_at_s == other.created_at_s
            and self.updated_at_s == other.updated_at_s
            and self.encounter_count == other.encounter_count
            and self.label == other.label
            and self.metadata == other.metadata
            and self.embedding.dtype == other.embedding.dtype
            and self.embedding.tobytes() == other.embedding.tobytes()
            and self.cause_centers_m.shape == other.cause_centers_m.shape
            and self.cause_centers_m.tobytes() == other.cause_centers_m.tobytes()
        )

    def __repr__(self) -> str:
        return (
            f"DangerEntry(entry_id={self.entry_id!r}, description={self.description!r}, "
            f"signal_kind={self.signal_kind!r}, encoder_id={self.encoder_id!r}, "
            f"D={self.embedding_dim}, V={self.n_voxels}, fitted={self.field is not None}, "
            f"encounter_count={self.encounter_count})"
        )

    __hash__ = None  # type: ignore[assignment]  # mutable dataclass with array fields

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dict; float32/float64 values survive JSON exactly."""
        return {
            "entry_id": self.entry_id,
            "description": self.description,
            "embedding": [float(v) for v in self.embedding],
            "encoder_id": self.encoder_id,
            "signal_kind": self.signal_kind,
            "field": None if self.field is None else self.field.to_dict(),
            "cause_centers_m": self.cause_centers_m.tolist(),
            "created_at_s": float(self.created_at_s),
            "updated_at_s": float(self.updated_at_s),  # type: ignore[arg-type]
            "encounter_count": int(self.encounter_count),
            "label": self.label,
            "metadata": dict(self.metadata),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DangerEntry:
        """Inverse of :meth:`to_dict`; raises ``ValueError`` naming a missing, unknown
        or bad key (``field`` holds :meth:`FieldParams.to_dict`'s keys, or null)."""
        if not isinstance(data, dict):
            raise ValueError(f"entry: expected a dict, got {type(data).__name__}")
        missing = [k for k in _REQUIRED_KEYS if k not in data]
        if missing:
            raise ValueError(f"{missing[0]}: missing key in danger entry (missing: {missing})")
        _unknown_keys(data, _REQUIRED_KEYS + _OPTIONAL_KEYS, "danger entry")
        field_data = data.get("field")
        metadata = data.get("metadata")
        return cls(
            **{k: data[k] for k in _REQUIRED_KEYS},
            field=None if field_data is None else _field_params(field_data),
            cause_centers_m=data.get("cause_centers_m", []),
            encounter_count=data.get("encounter_count", 1),
            label=data.get("label"),
            metadata={} if metadata is None else metadata,
        )
