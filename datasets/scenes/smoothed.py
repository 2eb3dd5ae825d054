"""The icosahedron smoothed by the paper's smoothing displacement, alone and with noise bumps
(the paper's Figure 1)."""

from __future__ import annotations

import numpy as np
import trimesh

from ..scene import Scene
from ..validation import POSITIVE, SEED, Int, Real, checked_params
from .common import fbm_amplitude, frame_camera, light_above, numeric_reference
from .icosphere import MAX_SUBDIVISIONS

_SUBDIVISIONS = Int(0, MAX_SUBDIVISIONS)


def _icosahedron(subdivisions: int, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mesh = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=1.0)
    v = np.asarray(mesh.vertices, np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return radius * v, np.asarray(mesh.faces), v.copy()


def _meta(v: np.ndarray, radius: float, bound: float, note: str) -> dict:
    return {
        "closed": True,
        "camera": frame_camera(v, (-0.3, 1.0, -0.35), extra_radius=bound),
        "light": light_above(v),
        "reference": numeric_reference(note),
        "inside_point": [0.0, 0.0, 0.0],
    }


@checked_params("scene 'icosphere-smooth'", subdivisions=_SUBDIVISIONS, radius=POSITIVE)
def icosphere_smooth(subdivisions: int = 0, radius: float = 1.0) -> Scene:
    """The icosahedron with the paper's smoothing displacement only (no analytic surface)."""
    v, f, n = _icosahedron(subdivisions, radius)
    return Scene(
        v, f, n, displacement={"type": "smooth"},
        name=f"icosphere-smooth-s{int(subdivisions)}-r{radius:g}",
        meta=_meta(v, radius, 0.25 * radius, "smoothing has no closed form"),
    )


@checked_params("scene 'bumpy'", subdivisions=_SUBDIVISIONS, radius=POSITIVE,
                relief=Real(0.0, 0.9, lo_open=True, hi_open=True, why="so that h > -radius"),
                frequency=POSITIVE, octaves=Int(1, 24), seed=SEED)
def bumpy(
    subdivisions: int = 0, radius: float = 1.0, relief: float = 0.5, frequency: float = 6.0,
    octaves: int = 3, seed: int = 1,
) -> Scene:
    """Smoothed icosahedron plus high-frequency fBm bumps bounded by ``relief`` x radius.

    With unit radial vertex normals the interpolated normal is P / radius, so every normal line
    is a ray from the centre and the shell condition (docs/algorithm.md, section 1) is
    h > -radius: relief 0.5 keeps it at subdivision 0. ``frequency`` is in cycles per radius.
    """
    v, f, n = _icosahedron(subdivisions, radius)
    gain = 0.5
    noise = {"type": "noise", "amplitude": fbm_amplitude(relief * radius, octaves, gain),
             "frequency": frequency / radius, "octaves": int(octaves), "gain": gain,
             "seed": int(seed)}
    return Scene(
        v, f, n, displacement={"type": "sum", "terms": [{"type": "smooth"}, noise]},
        name=(f"bumpy-s{int(subdivisions)}-r{radius:g}-rel{relief:g}-f{frequency:g}"
              f"-o{int(octaves)}-seed{int(seed)}"),
        meta=_meta(v, radius, (relief + 0.25) * radius, "smoothing plus noise"),
    )
