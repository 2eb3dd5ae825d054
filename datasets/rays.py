"""Rays: origins, directions and the accepted t range of each ray."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .validation import check_finite, check_shape


@dataclass(frozen=True)
class Rays:
    """A validated ray set. Directions need not be unit; t is measured in their units."""

    origins: np.ndarray      # (n,3) float64
    directions: np.ndarray   # (n,3) float64
    t_min: np.ndarray        # (n,) float64
    t_max: np.ndarray        # (n,) float64
    name: str = "rays"

    @classmethod
    def make(
        cls,
        origins: Any,
        directions: Any,
        t_min: Any = None,
        t_max: Any = None,
        name: str = "rays",
    ) -> Rays:
        """Validate and convert; errors name the field and the first offending ray."""
        o = check_finite("origins", check_shape("origins", origins, (None, 3)))
        d = check_finite("directions", check_shape("directions", directions, (len(o), 3)))
        length = np.linalg.norm(d, axis=1)
        bad = np.flatnonzero(length == 0)
        if bad.size:
            raise ValueError(f"directions: ray {bad[0]} has a zero-length direction")
        n = len(o)
        lo = _range("t_min", t_min, n, 0.0)
        hi = _range("t_max", t_max, n, np.inf)
        if np.isnan(lo).any() or np.isnan(hi).any():
            which = "t_min" if np.isnan(lo).any() else "t_max"
            row = int(np.flatnonzero(np.isnan(lo) | np.isnan(hi))[0])
            raise ValueError(f"{which}: ray {row} has NaN")
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            raise ValueError(f"t_min > t_max for ray {bad[0]} ({lo[bad[0]]} > {hi[bad[0]]})")
        return cls(o, d, lo, hi, name)

    def __len__(self) -> int:
        return int(len(self.origins))

    def subset(self, idx: np.ndarray) -> Rays:
        """The rays at ``idx``, as a new set."""
        return Rays(self.origins[idx], self.directions[idx], self.t_min[idx], self.t_max[idx],
                    self.name)


def _range(name: str, v: Any, n: int, default: float) -> np.ndarray:
    if v is None:
        return np.full(n, default)
    a = np.asarray(v, np.float64)
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name}: expected a scalar or shape ({n},), got {a.shape}")
    return np.ascontiguousarray(a)
