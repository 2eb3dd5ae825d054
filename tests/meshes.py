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


def twisted_sphere_arrays(subdivisions: int = 1, seed: int = 2, tilt_deg: float = 25.0,
                          lengths: tuple[float, float] | None = (0.8, 1.25)
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, normals) of a unit icosphere whose vertex normals are tilted by up to
    ``tilt_deg`` and, unless ``lengths`` is None, scaled to lengths drawn from that range."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(m.vertices, np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    t = np.cross(v, rng.normal(size=v.shape))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    a = np.radians(rng.uniform(0, tilt_deg, len(v)))
    n = np.cos(a)[:, None] * v + np.sin(a)[:, None] * t
    if lengths is not None:
        n *= rng.uniform(*lengths, (len(v), 1))
    return v, np.asarray(m.faces), n


def square_grid(cells: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, normals) of the unit square in z = 0 split into ``cells`` x ``cells``
    quads of two triangles each, with +z normals."""
    g = np.linspace(0.0, 1.0, cells + 1)
    X, Y = np.meshgrid(g, g, indexing="xy")
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    idx = np.arange((cells + 1) ** 2).reshape(cells + 1, cells + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, f, np.tile([0.0, 0.0, 1.0], (len(v), 1))


def level_cells(N: int) -> np.ndarray:
    """(N^2, 3 corners, 3) integer grid coordinates (i, j, k), i + j + k = N, of every level-N
    cell in direct's corner order: each upright cell, then the inverted one beside it."""
    cells = []
    for i in range(N):
        for j in range(N - i):
            k = N - 1 - i - j
            cells.append([(i + 1, j, k), (i, j + 1, k), (i, j, k + 1)])
            if k >= 1:
                cells.append([(i, j + 1, k), (i + 1, j, k), (i + 1, j + 1, k - 1)])
    return np.asarray(cells, np.int64)
