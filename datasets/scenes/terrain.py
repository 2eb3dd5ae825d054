"""The paper's terrain: a regular grid of 30 m cells displaced by multi-octave turbulence, seen
from eye height, with the detail level N chosen per triangle from the distance to the camera."""

from __future__ import annotations

import math

import numpy as np

from ..camera import Camera
from ..scene import Scene
from ..validation import MAX_COORD, POSITIVE, SEED, Int, Real, checked_params
from .common import numeric_reference

# 2 x 1024^2 = 2,097,152 triangles: the largest grid accepted.
MAX_CELLS = 1024
# Largest rendered side of the image the per-face levels are chosen for.
MAX_IMAGE_SIDE = 16384
N_CAP = 3162  # the paper's cap on the per-triangle N


def grid_mesh(cells: int, cell_size: float) -> tuple[np.ndarray, np.ndarray]:
    """A flat (cells x cells) grid in z = 0, two triangles per cell, counter-clockwise from +z."""
    g = np.arange(cells + 1, dtype=np.float64) * cell_size
    X, Y = np.meshgrid(g, g, indexing="xy")
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    idx = np.arange((cells + 1) ** 2, dtype=np.int32).reshape(cells + 1, cells + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    # Cell (row, col) -> faces 2 * (row * cells + col) (lower right) and + 1 (upper left).
    f = np.stack([np.stack([a, b, c], 1), np.stack([a, c, d], 1)], axis=1).reshape(-1, 3)
    return v, f


def grid_locate(x: float, y: float, cells: int, cell_size: float) -> tuple[int, np.ndarray]:
    """The face of ``grid_mesh`` over (x, y) and the barycentrics of (x, y) in it."""
    u, w = x / cell_size, y / cell_size
    col, row = min(int(u), cells - 1), min(int(w), cells - 1)
    s, t = u - col, w - row
    if s >= t:  # triangle (a, b, c): a = (0,0), b = (1,0), c = (1,1)
        return 2 * (row * cells + col), np.array([1 - s, s - t, t])
    return 2 * (row * cells + col) + 1, np.array([1 - t, s, t - s])  # (a, c, d), d = (0,1)


def detail_levels(scene: Scene, eye: np.ndarray, width: int, height: int, fov_deg: float,
                  cell_size: float, near: float, cap: int = N_CAP) -> np.ndarray:
    """Per-face N = clamp(round(k / d), 1, cap) with k = cell_size / pixel_angle, so that a
    micro-triangle's legs (cell_size / N) subtend about one pixel of the (width x height,
    vertical fov) view at distance d. d is a lower bound of the distance from the eye to the
    face: the distance to the centroid of the displaced corners minus the farthest corner's
    distance from it, and at least ``near`` (the eye height)."""
    pixel = 2 * math.tan(math.radians(fov_deg) / 2) / height
    k = cell_size / pixel
    F = scene.num_faces
    fid = np.repeat(np.arange(F, dtype=np.int32), 3)
    h = scene.heights(fid, np.tile(np.eye(3), (F, 1))).reshape(F, 3)
    S = scene.vertices[scene.faces] + h[..., None] * scene.normals[scene.faces]
    cen = S.mean(axis=1)
    rad = np.linalg.norm(S - cen[:, None], axis=2).max(axis=1)
    d = np.maximum(np.linalg.norm(cen - eye, axis=1) - rad, near)
    return np.clip(np.rint(k / d), 1, cap).astype(np.int32)


@checked_params("scene 'terrain'", cells=Int(2, MAX_CELLS), cell_size=POSITIVE,
                amplitude=Real(-MAX_COORD, MAX_COORD), frequency=POSITIVE,
                octaves=Int(1, 24), seed=SEED, eye_height=POSITIVE,
                width=Int(1, MAX_IMAGE_SIDE), height=Int(1, MAX_IMAGE_SIDE),
                fov_deg=Real(0.0, 180.0, lo_open=True, hi_open=True))
def terrain(
    cells: int = 235, cell_size: float = 30.0, amplitude: float = 220.0,
    frequency: float = 1 / 2400, octaves: int = 10, seed: int = 5, eye_height: float = 1.7,
    width: int = 640, height: int = 480, fov_deg: float = 50.0,
) -> Scene:
    """A 235 x 235 grid of 30 m cells (110,450 triangles) with turbulence; per-face N in meta.

    The camera stands ``eye_height`` metres above the displaced ground a fifth of the way in
    from one corner and looks across the terrain; ``meta["N_per_face"]`` holds N per triangle
    from its distance (``detail_levels``), capped at 3,162 as in the paper.
    """
    cells = int(cells)
    v, f = grid_mesh(cells, cell_size)
    n = np.tile([0.0, 0.0, 1.0], (len(v), 1))
    spec = {"type": "noise", "amplitude": float(amplitude), "frequency": float(frequency),
            "octaves": int(octaves), "gain": 0.5, "lacunarity": 2.0, "seed": int(seed),
            "turbulence": True}
    side = cells * cell_size
    sc = Scene(
        v, f, n, displacement=spec,
        name=(f"terrain-c{cells}-cs{cell_size:g}-a{amplitude:g}-f{frequency:g}-o{int(octaves)}"
              f"-seed{int(seed)}-e{eye_height:g}"),
    )
    # Eye above the displaced ground at (0.2, 0.2) of the side, looking toward the far corner.
    ex, ey = 0.2 * side, 0.2 * side
    face, bary = grid_locate(ex, ey, cells, cell_size)
    ground = float(sc.heights(np.array([face], np.int32), bary[None])[0])
    eye = np.array([ex, ey, ground + eye_height])
    target = np.array([0.75 * side, 0.8 * side, ground + eye_height - 0.02 * side])
    levels = detail_levels(sc, eye, width, height, fov_deg, cell_size, near=eye_height)
    sc.meta.update({
        "closed": False,
        "camera": Camera(tuple(eye.tolist()), tuple(target.tolist()), (0.0, 0.0, 1.0),
                         fov_deg).as_dict(),
        # A low sun (about 12 degrees over the far terrain): at the old 35 degrees no visible
        # point was in shadow (0 of 12,171 shadow rays at 160x120 blocked), so the shadow rays
        # measured nothing; here about 10 % are.
        "light": [0.5 * side, -0.5 * side, 2.0 * amplitude + 0.17 * side],
        "reference": numeric_reference("turbulence has no closed form"),
        "N_per_face": levels,
        "N_cap": N_CAP,
        "N_rule": (f"N = clamp(round(k / d), 1, {N_CAP}), d = lower bound of the eye-to-face "
                   "distance (displaced corners), at least the eye height, "
                   f"k = cell_size / pixel angle at {width}x{height}, fov {fov_deg:g} deg"),
        "image_size": [int(width), int(height)],
    })
    return sc
