"""Rays: origins, directions and the accepted t range of each ray."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .validation import (
    check_directions,
    check_finite,
    check_per_ray,
    check_points,
    check_shape,
    first_bad,
)


@dataclass(frozen=True)
class Rays:
    """A validated ray set. Directions need not be unit; t is measured in their units.

    Every construction validates (``Rays(...)`` as well as ``Rays.make``), so no unchecked
    array reaches the C++ kernels: lengths agree, values are finite (t_max may be +inf),
    directions are non-zero and of a representable length (``datasets/validation.py``).
    """

    origins: np.ndarray      # (n,3) float64
    directions: np.ndarray   # (n,3) float64
    t_min: np.ndarray        # (n,) float64
    t_max: np.ndarray        # (n,) float64
    name: str = "rays"

    def __post_init__(self) -> None:
        o = check_points("origins", self.origins)
        d = check_finite("directions", check_shape("directions", self.directions, (len(o), 3)))
        d = check_directions("directions", d)
        n = len(o)
        lo = check_per_ray("t_min", self.t_min, n, 0.0)
        hi = check_per_ray("t_max", self.t_max, n, np.inf)
        row = first_bad(lo == np.inf)
        if row is not None:
            raise ValueError(f"t_min[{row}] is +inf")
        row = first_bad(lo > hi)
        if row is not None:
            raise ValueError(f"t_min > t_max for ray {row} ({lo[row]} > {hi[row]})")
        for k, v in (("origins", o), ("directions", d), ("t_min", lo), ("t_max", hi)):
            object.__setattr__(self, k, v)

    @classmethod
    def make(
        cls,
        origins: Any,
        directions: Any,
        t_min: Any = None,
        t_max: Any = None,
        name: str = "rays",
    ) -> Rays:
        """Validate and convert; errors name the field and the first offending ray.
        t_min defaults to 0, t_max to +inf; either may be a scalar."""
        return cls(origins, directions, t_min, t_max, name)

    def __len__(self) -> int:
        return int(len(self.origins))

    def subset(self, idx: np.ndarray) -> Rays:
        """The rays at ``idx``, as a new set."""
        return Rays(self.origins[idx], self.directions[idx], self.t_min[idx], self.t_max[idx],
                    self.name)
