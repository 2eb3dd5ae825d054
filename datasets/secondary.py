"""The one secondary-ray rule every method honours: where a ray leaving a hit point starts.

A ray that starts exactly on the surface it leaves re-hits it at t ~ 0 about half the time,
in every method (the hit point o + t d is rounded, and t_min = 0 is inside the closed
interval [t_min, t_max] that ``Method.trace`` honours). The rule, after pbrt-v4's offset
of the ray origin along the geometric normal (``OffsetRayOrigin``), is:

    origin = p + s * delta * n,   s = +1 if d . n >= 0 else -1,   t_min = 0,
    delta  = OFFSET_ULPS * 2^-24 * max(|p|_inf, extent)

with n the unit geometric normal of the hit (``Hits.normal``, the micro-triangle's) and
``extent`` the largest absolute coordinate of the scene's shell (``offset_extent``).

Why this delta: the least precise method, ``pretess``, intersects the float32 rounding of the
micro-surface from a float32 origin. Each rounding moves a point by at most half a float32
ulp per coordinate, 2^-24 |x| relative (unit roundoff), so along the normal the float32
triangle lies within sqrt(3) 2^-24 max|x| of the double one and the float32 origin within as
much of p; Embree's float32 plane test adds a few more ulps. max|x| over the triangle is at
most the scene's extent (a triangle can be much larger than |p| at coarse N), hence the
max. OFFSET_ULPS = 64 is about 20 times that sum, so the origin is on the outgoing side of
the hit micro-triangle's plane in every method's arithmetic; in double (``direct``,
``march``) the error of the hit point is about 2^-53 |p| and this is a large margin. The cost
is a gap of delta (3.8e-6 of the extent): geometry nearer than that to the hit point along
the normal is skipped. A benchmark that starts every method's rays from one reference surface
needs more (the distance between the reference and coarser level-N surfaces): pass a larger
``delta`` (``raysets.shadow`` and ``ao`` take ``offset=``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .scene import Scene
from .validation import check_finite, check_shape

# Float32 ulps of the offset (see the module docstring): delta = 64 * 2^-24 * magnitude.
OFFSET_ULPS = 64
OFFSET_REL = OFFSET_ULPS * 2.0**-24


def offset_extent(scene: Scene) -> float:
    """The largest absolute coordinate of ``scene``'s displaced shell (vertices plus the
    largest |h| times the largest normal length): float32 rounds coordinates relative to it."""
    ln = float(np.linalg.norm(scene.normals, axis=1).max())
    hmax = float(max(np.abs(scene.h_lo).max(), np.abs(scene.h_hi).max()))
    return float(np.abs(scene.vertices).max() + hmax * ln)


def offset_distance(points: np.ndarray, extent: float) -> np.ndarray:
    """delta of the rule for each point: OFFSET_REL * max(|p|_inf, extent)."""
    return OFFSET_REL * np.maximum(np.abs(points).max(axis=1), float(extent))


def spawn(points: Any, normals: Any, directions: Any, extent: float,
          delta: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Origins and t_min of rays leaving hit ``points`` (n,3) with geometric ``normals`` (n,3,
    any length, not zero) along ``directions`` (n,3): each origin moves off the surface by
    delta (``offset_distance`` unless given, a scalar or (n,)) along the normal, to the side
    the direction leaves by; t_min is 0."""
    p = check_finite("points", check_shape("points", points, (None, 3)))
    n = check_finite("normals", check_shape("normals", normals, (len(p), 3)))
    d = check_finite("directions", check_shape("directions", directions, (len(p), 3)))
    ln = np.linalg.norm(n, axis=1)
    bad = np.flatnonzero(ln == 0)
    if bad.size:
        raise ValueError(f"normals: row {bad[0]} is zero (a miss?); pass hit points only")
    n = n / ln[:, None]
    side = np.where(np.einsum("ij,ij->i", d, n) >= 0, 1.0, -1.0)
    dist = offset_distance(p, extent) if delta is None else np.broadcast_to(
        np.asarray(delta, np.float64), (len(p),))
    return p + (side * dist)[:, None] * n, np.zeros(len(p))
