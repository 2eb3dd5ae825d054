"""Base meshes for the agreement tests: three different shapes and normal fields."""

from __future__ import annotations

import numpy as np
import trimesh

import dispbench as db


def tilted_icosphere(seed: int = 7, max_tilt_deg: float = 25.0) -> db.Scene:
    """Icosphere (80 faces) with vertex normals tilted by up to ``max_tilt_deg`` and an
    off-centre sphere displacement, so that h varies strongly and normals disagree."""
    mesh = trimesh.creation.icosphere(subdivisions=1)
    v = np.asarray(mesh.vertices)
    rng = np.random.default_rng(seed)
    radial = v / np.linalg.norm(v, axis=1, keepdims=True)
    tangent = np.cross(radial, rng.normal(size=v.shape))
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    ang = np.radians(rng.uniform(0, max_tilt_deg, len(v)))
    n = np.cos(ang)[:, None] * radial + np.sin(ang)[:, None] * tangent
    spec = {"type": "sum", "terms": [
        {"type": "sphere", "radius": 1.08, "center": [0.05, -0.03, 0.02]},
        {"type": "constant", "value": -0.02},
    ]}
    return db.Scene(v, mesh.faces, n, displacement=spec, name="tilted-icosphere")


def wavy_sheet(n_cells: int = 4) -> db.Scene:
    """An open, bent height-field sheet with non-parallel normals and a sphere displacement
    whose centre lies far below it, so the heights vary across the sheet."""
    xs = np.linspace(-1, 1, n_cells + 1)
    X, Y = np.meshgrid(xs, xs)
    Z = 0.15 * np.sin(2 * X) * np.cos(1.5 * Y)
    v = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    faces = []
    for i in range(n_cells):
        for j in range(n_cells):
            a = i * (n_cells + 1) + j
            b, c, d = a + 1, a + n_cells + 1, a + n_cells + 2
            faces += [[a, b, d], [a, d, c]]
    mesh = trimesh.Trimesh(v, faces, process=False)
    n = np.asarray(mesh.vertex_normals)
    spec = {"type": "scale", "factor": 0.5,
            "of": {"type": "sphere", "radius": 3.0, "center": [0.3, 0.2, -2.9]}}
    return db.Scene(v, np.asarray(faces), n, displacement=spec, name="wavy-sheet")
