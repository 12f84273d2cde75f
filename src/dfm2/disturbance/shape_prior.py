"""Per-class shape prior: the disturbance *shape* (ℓxy, ℓz) fixed by object class.

§IV-D-2 keeps Bayesian inference tractable by fixing the spatial shape per class
and treating only the intensity as uncertain. A :class:`ShapePriorTable` holds that
shape for each class label, either set by hand (a user who knows that "ceiling
vent" plumes are 0.5 m wide and 2 m tall) or pooled from the fields already fitted
for that class (geometric mean of the length scales, which are positive and spread
multiplicatively).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dfm2.disturbance.kernel_field import KernelFieldConfig, VoxelKernelField


@dataclass(frozen=True)
class ShapePrior:
    """Length scales (ℓxy, ℓz) [m] for one class and how many fits they pool."""

    length_scale_xy_m: float
    length_scale_z_m: float
    n_fields: int = 0

    def __post_init__(self) -> None:
        for name in ("length_scale_xy_m", "length_scale_z_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {value!r}")

    @property
    def length_scales_m(self) -> tuple[float, float]:
        """(ℓxy, ℓz) [m]."""
        return (self.length_scale_xy_m, self.length_scale_z_m)


class ShapePriorTable:
    """Mapping class label → :class:`ShapePrior`, case- and whitespace-insensitive."""

    def __init__(self, priors: dict[str, ShapePrior] | None = None) -> None:
        self._priors: dict[str, ShapePrior] = {}
        for label, prior in (priors or {}).items():
            self.set(label, prior)

    @staticmethod
    def _key(label: str) -> str:
        key = " ".join(str(label).lower().split())
        if not key:
            raise ValueError("label: must be a non-empty class name")
        return key

    def set(self, label: str, prior: ShapePrior) -> None:
        """Fix the shape of ``label`` by hand."""
        self._priors[self._key(label)] = prior

    def get(self, label: str) -> ShapePrior | None:
        """The prior for ``label``, or None when the class has none."""
        return self._priors.get(self._key(label))

    def observe(self, label: str, field: VoxelKernelField) -> ShapePrior:
        """Pool a fitted field's length scales into the class prior (geometric mean)."""
        xy, z = np.log(field.length_scales_m)
        old = self.get(label)
        if old is None:
            new = ShapePrior(float(np.exp(xy)), float(np.exp(z)), 1)
        else:
            n = old.n_fields
            mean_xy = (n * np.log(old.length_scale_xy_m) + xy) / (n + 1)
            mean_z = (n * np.log(old.length_scale_z_m) + z) / (n + 1)
            new = ShapePrior(float(np.exp(mean_xy)), float(np.exp(mean_z)), n + 1)
        self._priors[self._key(label)] = new
        return new

    def make_field(self, label: str, config: KernelFieldConfig | None = None) -> VoxelKernelField:
        """An unfitted field for ``label``: shape fixed when the class has a prior,
        free (to be fitted) otherwise."""
        prior = self.get(label)
        return VoxelKernelField(
            config, fixed_length_scales_m=None if prior is None else prior.length_scales_m
        )

    def __contains__(self, label: object) -> bool:
        return isinstance(label, str) and self._key(label) in self._priors

    def __len__(self) -> int:
        return len(self._priors)

    def to_dict(self) -> dict[str, dict[str, float | int]]:
        """JSON-friendly {label: {length_scale_xy_m, length_scale_z_m, n_fields}}."""
        return {
            k: {
                "length_scale_xy_m": p.length_scale_xy_m,
                "length_scale_z_m": p.length_scale_z_m,
                "n_fields": p.n_fields,
            }
            for k, p in self._priors.items()
        }

    @classmethod
    def from_dict(cls, data: dict[str, dict[str, float | int]]) -> ShapePriorTable:
        """Inverse of :meth:`to_dict`; ValueError names the bad label."""
        table = cls()
        for label, entry in data.items():
            try:
                table.set(
                    label,
                    ShapePrior(
                        float(entry["length_scale_xy_m"]),
                        float(entry["length_scale_z_m"]),
                        int(entry.get("n_fields", 0)),
                    ),
                )
            except (KeyError, TypeError) as exc:
                raise ValueError(f"shape prior {label!r}: missing or bad value ({exc})") from None
        return table
