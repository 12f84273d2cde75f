"""Interface of an operational monitoring signal ν(t) (paper §III-A, Eq. 1).

A signal turns a batch of raw observations into one non-negative scalar per
sample, ν (N,) float64, in the unit it reports in ``unit``.  The detector only
ever sees ν, so any embodiment-specific quantity (tracking error, estimator
covariance, wheel slip, motor current ...) can stand behind the same detector
as long as it implements :class:`Signal`.

A signal declares the keyword arrays it needs in ``inputs``; callers holding a
whole observation dict can use :func:`evaluate_signal`, which picks those keys
and raises ``ValueError`` naming a missing one.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray


@runtime_checkable
class Signal(Protocol):
    """Batch operational signal ν: keyword arrays with a leading batch axis N → (N,)."""

    @property
    def name(self) -> str:
        """Registry name, e.g. ``"tracking_error"``."""
        ...

    @property
    def unit(self) -> str:
        """Unit of ν, e.g. ``"m"`` or ``"m²"``."""
        ...

    @property
    def inputs(self) -> tuple[str, ...]:
        """Names of the keyword arrays :meth:`evaluate` needs."""
        ...

    def evaluate(self, **arrays: Any) -> NDArray[np.float64]:
        """ν for each of the N samples, shape (N,), float64, finite.

        Raises ``ValueError`` naming the offending argument on bad shapes or
        non-finite input.
        """
        ...


def evaluate_signal(signal: Signal, arrays: Mapping[str, ArrayLike]) -> NDArray[np.float64]:
    """Evaluate ``signal`` on the entries of ``arrays`` it declares in ``signal.inputs``.

    Extra keys are ignored (an observation dict usually carries more than one
    signal needs); a missing key raises ``ValueError`` naming it.
    """
    missing = [key for key in signal.inputs if key not in arrays]
    if missing:
        raise ValueError(
            f"{missing[0]}: required by signal {signal.name!r} but not in arrays "
            f"(has {sorted(arrays)})"
        )
    return signal.evaluate(**{key: arrays[key] for key in signal.inputs})
