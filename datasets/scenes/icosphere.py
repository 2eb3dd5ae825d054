"""The icosahedron pushed onto a sphere: the paper's Figure 4, with analytic ground truth."""

from __future__ import annotations

import numpy as np
import trimesh

from ..camera import Camera
from ..scene import Scene
from ..validation import POSITIVE, Int, checked_params

# 20 x 4^8 = 1,310,720 faces: the largest subdivision accepted (each level quadruples the
# faces; 9 and up take minutes and gigabytes before any method runs).
MAX_SUBDIVISIONS = 8


@checked_params("scene 'icosphere'", subdivisions=Int(0, MAX_SUBDIVISIONS), radius=POSITIVE)
def icosphere(subdivisions: int = 0, radius: float = 1.0) -> Scene:
    """The icosahedron pushed onto its sphere (analytic reference).

    20 faces at ``subdivisions=0`` (x4 per level, at most 8), vertices at ``radius``, unit radial
    normals, displaced onto the sphere of the same radius.
    """
    mesh = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=1.0)
    v = np.asarray(mesh.vertices, np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)  # exactly unit before scaling
    normals = v.copy()
    return Scene(
        radius * v,
        np.asarray(mesh.faces),
        normals,
        displacement={"type": "sphere", "radius": float(radius), "center": [0.0, 0.0, 0.0]},
        name=f"icosphere-s{int(subdivisions)}-r{radius:g}",
        meta={
            "closed": True,
            "camera": Camera((0.3 * radius, -3.2 * radius, 1.1 * radius), (0, 0, 0)).as_dict(),
            "light": [2.0 * radius, -2.0 * radius, 3.0 * radius],
            "reference": {"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": float(radius)},
            "inside_point": [0.0, 0.0, 0.0],
        },
    )
