"""Input validation shared by every package.

Each helper raises ``ValueError`` whose message starts with the argument's name,
so a user sees *which* input is wrong instead of a traceback from inside NumPy.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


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


def check_rigid_transform(T: NDArray[np.float64], name: str, atol: float) -> None:
    """Raise unless the (4, 4) float ``T`` (shape and finiteness checked by the caller)
    is a rigid transform: last row [0, 0, 0, 1], rotation block orthonormal with
    det +1, each within ``atol``."""
    R = T[:3, :3]
    if not (
        np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=atol)
        and np.allclose(R.T @ R, np.eye(3), atol=atol)
        and abs(np.linalg.det(R) - 1.0) <= atol
    ):
        raise ValueError(
            f"{name}: not a rigid transform (rotation block must be orthonormal with "
            "det +1, last row [0, 0, 0, 1])"
        )
