"""Scene metadata helpers shared by the scene generators and the mesh reader
(``mesh_io.py``): camera framing, a light, vertex normals, the numeric-reference note. Outside
the ``scenes`` package so that ``mesh_io`` needs nothing of it (no import loop)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .camera import Camera


def frame_camera(
    vertices: np.ndarray, view_dir: Any, fov_deg: float = 40.0, margin: float = 0.62,
    extra_radius: float = 0.0, up: Any = (0.0, 0.0, 1.0),
) -> dict[str, Any]:
    """A Camera dict looking along ``view_dir`` at the bounding box centre, far enough back that
    the bounding sphere (radius grown by ``extra_radius``, e.g. the displacement bound) fits the
    vertical field of view with ``margin``."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(hi - lo)) / 2 + extra_radius
    d = np.asarray(view_dir, np.float64)
    d /= np.linalg.norm(d)
    dist = margin * radius / math.sin(math.radians(fov_deg) / 2)
    eye = centre - dist * d
    return Camera(tuple(float(x) for x in eye), tuple(float(x) for x in centre),
                  tuple(float(x) for x in up), fov_deg).as_dict()


def light_above(vertices: np.ndarray, direction: Any = (2.0, -2.0, 3.0)) -> list[float]:
    """A point light a few bounding radii away in ``direction`` from the centre."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    radius = float(np.linalg.norm(hi - lo)) / 2
    d = np.asarray(direction, np.float64)
    return (0.5 * (lo + hi) + radius * d).tolist()


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals (the sum of the adjacent faces' cross products)."""
    p0, p1, p2 = (vertices[faces[:, c]] for c in range(3))
    fn = np.cross(p1 - p0, p2 - p0)
    acc = np.zeros_like(vertices, dtype=np.float64)
    for c in range(3):
        np.add.at(acc, faces[:, c], fn)
    return np.ascontiguousarray(acc / np.linalg.norm(acc, axis=1, keepdims=True))


def numeric_reference(note: str) -> dict[str, Any]:
    """The reference of a scene without an analytic surface: a documented high-detail trace."""
    return {
        "type": "numeric",
        "how": "direct at 4x the largest N swept (capped), as harness/references.py makes it",
        "note": note,
    }
