"""Input validation shared by every package.

Each helper raises ``ValueError`` whose message starts with the argument's name,
so a user sees *which* input is wrong instead of a traceback from inside NumPy.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray

CONSTANT_RTOL = 1e-9
"""Relative tolerance of "constant": values whose spread is at most this fraction of
their magnitude differ by rounding and accumulated float error, not by information
(a float64 carries ~16 digits; a signal computed through a simulator or a filter
keeps far fewer). Used wherever a spread or a scale is compared with "zero"."""


def as_float_array(
    value: ArrayLike,
    name: str,
    *,
    ndim: int | None = None,
    last_dim: int | None = None,
    min_rows: int = 0,
    allow_nonfinite: bool = False,
) -> NDArray[np.float64]:
    """Convert ``value`` to a float64 array and check its shape and finiteness.

    Parameters
    ----------
    value: anything ``np.asarray`` accepts.
    name: the argument name used in error messages.
    ndim: required number of dimensions, if any.
    last_dim: required size of the last axis, if any (e.g. 3 for (N, 3) points).
    min_rows: minimum size of the first axis.
    allow_nonfinite: accept NaN / inf entries.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: cannot be read as a float array ({exc})") from None
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name}: expected {ndim}-D array, got shape {arr.shape}")
    if last_dim is not None and (arr.ndim == 0 or arr.shape[-1] != last_dim):
        raise ValueError(f"{name}: expected last dimension {last_dim}, got shape {arr.shape}")
    if min_rows and (arr.ndim == 0 or arr.shape[0] < min_rows):
        got = 0 if arr.ndim == 0 else arr.shape[0]
        raise ValueError(f"{name}: needs at least {min_rows} rows, got {got}")
    if not allow_nonfinite and not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(f"{name}: contains {bad} non-finite value(s) (NaN or inf)")
    return arr


def as_points(value: ArrayLike, name: str, *, min_rows: int = 1) -> NDArray[np.float64]:
    """(N, 3) finite float64 points; a single (3,) point is promoted to (1, 3)."""
    arr = as_float_array(value, name)
    if arr.shape == (3,):
        arr = arr[None, :]
    return as_float_array(arr, name, ndim=2, last_dim=3, min_rows=min_rows)


def is_constant(values: NDArray[np.float64], rtol: float = CONSTANT_RTOL) -> bool:
    """Whether the finite ``values`` (any shape) are constant to within ``rtol`` of
    their largest magnitude: ``max − min <= rtol · max|v|``. Scale-free (``v`` and
    ``1e200 · v`` answer alike); empty, single-valued and all-zero arrays are constant.
    A bare ``ptp == 0`` misses constants that rounding left a few ulps apart."""
    if values.size == 0:
        return True
    spread = float(np.max(values)) - float(np.min(values))
    return spread <= rtol * float(np.max(np.abs(values)))


def is_negligible(value: float, reference: float, rtol: float = CONSTANT_RTOL) -> bool:
    """Whether ``|value| <= rtol · |reference|``: a spread or scale ``value`` that is
    rounding noise next to the magnitude ``reference`` (both in the same unit)."""
    return abs(value) <= rtol * abs(reference)


def check_same_length(a: np.ndarray, a_name: str, b: np.ndarray, b_name: str) -> None:
    """Raise if the first axes of ``a`` and ``b`` differ."""
    if a.shape[0] != b.shape[0]:
        raise ValueError(
            f"{b_name}: has {b.shape[0]} rows but {a_name} has {a.shape[0]}; they must match"
        )


def check_positive(value: float, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as float after checking it is finite and > 0 (or >= 0)."""
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: must be finite and {bound}, got {value!r}")
    return v


def check_rgb(value: ArrayLike, name: str) -> NDArray[np.uint8]:
    """``value`` as a non-empty (H, W, 3) uint8 array (not copied, not converted)."""
    arr = np.asarray(value)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3 or arr.size == 0:
        raise ValueError(f"{name}: expected (H, W, 3) uint8, got {arr.shape} {arr.dtype}")
    return arr


_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_LAST_ROW.setflags(write=False)
_EYE3 = np.eye(3)
_EYE3.setflags(write=False)


def all_close(a: NDArray[np.float64], b: NDArray[np.float64], atol: float = 1e-8) -> bool:
    """``np.allclose(a, b, atol=atol)`` (rtol 1e-5, NaN never close) for finite ``b``,
    without its per-call overhead (the checks run on every frame and pose)."""
    return bool(np.all(np.abs(a - b) <= atol + 1e-5 * np.abs(b)))


def check_rigid_transform(T: NDArray[np.float64], name: str, atol: float) -> None:
    """Raise unless the (4, 4) float ``T`` (shape and finiteness checked by the caller)
    is a rigid transform: last row [0, 0, 0, 1], rotation block orthonormal with
    det +1, each within ``atol``."""
    R = T[:3, :3]
    if not (
        all_close(T[3], _LAST_ROW, atol)
        and all_close(R.T @ R, _EYE3, atol)
        and abs(np.linalg.det(R) - 1.0) <= atol
    ):
        raise ValueError(
            f"{name}: not a rigid transform (rotation block must be orthonormal with "
            "det +1, last row [0, 0, 0, 1])"
        )


def check_number_fields(
    obj: object,
    names: Iterable[str],
    *,
    low: float = 0,
    high: float = math.inf,
    strict: bool = False,
    optional: bool = False,
    what: str = "a finite number",
    prefix: str = "",
) -> None:
    """Check that each attribute ``names`` of ``obj`` (a config dataclass, typically in
    its ``__post_init__``) is a real number in range; raise ``ValueError`` naming the
    first one that is not.

    A value passes when it is an ``int`` or ``float`` (``bool`` and strings refused,
    nothing converted), finite, ``low <= v <= high``, and ``v != low`` if ``strict``;
    with ``optional`` a ``None`` passes too. The message is

        ``f"{prefix}{name}: must be {what} {bound}, got {value!r}"``

    with ``bound`` ``"> low"`` (``strict``), ``"in [low, high]"`` (finite ``high``)
    or ``">= low"``, the bounds printed as given (``0`` → ``"> 0"``, ``0.0`` →
    ``"> 0.0"``); with no bound at all (``low=-math.inf``) it is
    ``f"{prefix}{name}: must be {what}, got {value!r}"``. So::

        check_number_fields(cfg, ("timeout_s",), strict=True)  # finite and > 0
        check_number_fields(cfg, ("weight",))                  # finite and >= 0
        check_number_fields(cfg, ("keep_ratio",), high=1)      # in [0, 1]
        check_number_fields(cfg, ("threshold",), low=-1, high=1, what="a cosine similarity")
        check_number_fields(cfg, ("latency_s",), optional=True,
                            what="None or a finite number", prefix="reasoner.")
        check_number_fields(cfg, ("offset",), low=-math.inf)  # any finite number

    ``prefix`` makes the name a dotted path (``"planner."``) in nested configs.
    """
    for name in names:
        v = getattr(obj, name)
        if optional and v is None:
            continue
        ok = not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)
        if not ok or v < low or v > high or (strict and v == low):
            bound = (
                f"> {low}" if strict else f">= {low}" if high == math.inf else f"in [{low}, {high}]"
            )
            if low == -math.inf and high == math.inf:
                bound = ""
            raise ValueError(f"{prefix}{name}: must be {what}{bound and ' '}{bound}, got {v!r}")


def check_finite_tuple_fields(obj: object, names: Iterable[str], *, prefix: str = "") -> None:
    """Check that each attribute ``names`` of ``obj`` is a (possibly nested) tuple or
    list of finite real numbers (``int`` or ``float``, not ``bool``) — a point
    (x, y, z), a (min, max) range, a list of pairs; else ``ValueError``
    ``f"{prefix}{name}: must hold finite numbers, got {value!r}"``. Lengths and
    ranges are the caller's to check."""
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, tuple | list) and _finite_leaves(v)):
            raise ValueError(f"{prefix}{name}: must hold finite numbers, got {v!r}")


def _finite_leaves(value: object) -> bool:
    if isinstance(value, tuple | list):
        return all(_finite_leaves(item) for item in value)
    return not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)


def check_count_fields(
    obj: object, names: Iterable[str], *, low: int = 1, prefix: str = ""
) -> None:
    """Check that each attribute ``names`` of ``obj`` is an ``int`` (``bool`` refused,
    no float however whole) >= ``low``; else ``ValueError``
    ``f"{prefix}{name}: must be an integer >= {low}, got {value!r}"``."""
    for name in names:
        v = getattr(obj, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ValueError(f"{prefix}{name}: must be an integer >= {low}, got {v!r}")


def check_count(value: object, name: str, *, low: int = 1, high: int, limit: str = "") -> int:
    """``value`` if it is an ``int`` (``bool`` refused) in ``[low, high]``; else
    ``ValueError`` ``f"{name}: must be an integer in [{low}, {high}], got {value!r}"``,
    with `` (the limit, {limit})`` after the range when ``limit`` names the constant
    that sets ``high`` (a size checked before any work is sized by it)."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        named = f" (the limit, {limit})" if limit else ""
        raise ValueError(f"{name}: must be an integer in [{low}, {high}]{named}, got {value!r}")
    return value
