"""Screen-adaptive detail (``N="screen"``): per-face levels from a camera, so that every
micro-triangle edge subtends at most about one pixel; the paper's terrain rule
(``datasets/scenes/terrain.py``, ``detail_levels``) generalised to any mesh.

For face f with displaced corners S_i = p_i + h(p_i) n_i, L_f is its longest edge |S_i - S_j|
and d_f a lower bound of its distance from the eye (the distance to the corners' centroid
minus the farthest corner's distance from it, at least ``near``). A level-N face has
micro-edges of about L_f / N (the grid's edges are the base edges over N, displaced), which
subtend at most L_f / (N d_f) radians; N_f = ceil(L_f / (pixel d_f)), clamped to [1, cap],
with pixel = 2 tan(fov / 2) / height the angle of one pixel of the (width x height) view. The
levels may differ between neighbours: the conforming edges keep the surface closed.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .scene import Scene

# Largest level the rule picks (the paper's terrain capped its levels at 3,162).
SCREEN_CAP = 4096
# The view size when the scene's meta names none (the 640 x 480 renders).
SCREEN_SIZE = (640, 480)
# Nearest distance assumed, relative to the scene's size (an eye inside a shell would ask for
# an unbounded level).
NEAR_REL = 1e-4


def screen_levels(scene: Scene, camera: Any = None, size: tuple[int, int] | None = None,
                  cap: int = SCREEN_CAP, near: float | None = None) -> np.ndarray:
    """(F,) int32 levels with every micro-edge at most about a pixel from ``camera`` (a dict
    with ``eye`` and ``fov_deg``, as in ``scene.meta["camera"]``, the default) in a view of
    ``size = (width, height)`` pixels (default ``scene.meta["image_size"]``, else 640 x 480)."""
    cam = scene.meta.get("camera") if camera is None else camera
    if not isinstance(cam, dict) or "eye" not in cam:
        raise ValueError(f"N: 'screen' needs a camera (scene.meta['camera'] with 'eye' and "
                         f"'fov_deg'); scene {scene.name!r} has {cam!r}")
    eye = np.asarray(cam["eye"], np.float64)
    fov = float(cam.get("fov_deg", 40.0))
    if eye.shape != (3,) or not np.all(np.isfinite(eye)) or not 0 < fov < 180:
        raise ValueError(f"N: 'screen': camera eye must be 3 finite numbers and fov_deg in "
                         f"(0, 180), got eye={cam['eye']!r}, fov_deg={fov!r}")
    w, h = size if size is not None else scene.meta.get("image_size", SCREEN_SIZE)
    if int(h) < 1 or int(w) < 1:
        raise ValueError(f"N: 'screen': the view size must be positive, got {w}x{h}")
    pixel = 2 * math.tan(math.radians(fov) / 2) / int(h)
    F = scene.num_faces
    fid = np.repeat(np.arange(F, dtype=np.int32), 3)
    hts = scene.heights(fid, np.tile(np.eye(3), (F, 1))).reshape(F, 3)
    S = scene.vertices[scene.faces] + hts[..., None] * scene.normals[scene.faces]
    L = np.max(np.linalg.norm(S - np.roll(S, 1, axis=1), axis=2), axis=1)
    cen = S.mean(axis=1)
    rad = np.linalg.norm(S - cen[:, None], axis=2).max(axis=1)
    floor = NEAR_REL * scene.size if near is None else float(near)
    d = np.maximum(np.linalg.norm(cen - eye, axis=1) - rad, floor)
    return np.clip(np.ceil(L / (pixel * d)), 1, cap).astype(np.int32)
