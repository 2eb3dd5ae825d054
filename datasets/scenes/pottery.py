"""A lathe-made pot (the paper's pottery): 4,680 base triangles, smooth normals, noise relief."""

from __future__ import annotations

import numpy as np

from ..scene import Scene
from ..validation import POSITIVE, SEED, Bool, Int, Real, checked_params
from .common import fbm_amplitude, frame_camera, light_above, numeric_reference, vertex_normals

# 60 profile samples off the axis x 39 around: 59 quad bands (2 x 39 each) + 2 pole fans
# (39 each) = 4,680 triangles, the paper's count.
PROFILE_SAMPLES = 60
AROUND = 39
WALL = 0.05       # wall thickness (pot height 1)
BOTTOM = 0.06     # bottom thickness
DEFAULT_N = 80    # the paper's detail level for the pottery


def _outer_radius(z: np.ndarray) -> np.ndarray:
    """Outer wall radius at height z in [0, 1]: a foot, a round belly, a neck and a flared lip."""
    return (0.17 + 0.17 * np.exp(-(((z - 0.38) / 0.24) ** 2))
            + 0.06 * np.clip((z - 0.72) / 0.28, 0, None) ** 2)


def _profile_curve() -> np.ndarray:
    """The closed profile (r, z) from the outer bottom pole, out and up the outside, over the lip,
    down the inside to the inner bottom pole, densely sampled."""
    zs = np.linspace(0.0, 1.0, 600)
    outer = np.stack([_outer_radius(zs), zs], 1)
    r0 = outer[0, 0]
    base = np.stack([np.linspace(0.0, r0, 200, endpoint=False), np.zeros(200)], 1)
    # The lip: a half circle over the wall's top.
    c = np.array([float(_outer_radius(np.array([1.0]))[0]) - WALL / 2, 1.0])
    ang = np.linspace(0.0, np.pi, 40)[1:-1]
    lip = c + (WALL / 2) * np.stack([np.cos(ang), np.sin(ang)], 1)
    zi = np.linspace(1.0, BOTTOM, 600)
    inner = np.stack([_outer_radius(zi) - WALL, zi], 1)
    ri = inner[-1, 0]
    inner_base = np.stack([np.linspace(ri, 0.0, 200)[1:], np.full(199, BOTTOM)], 1)
    return np.concatenate([base, outer, lip, inner, inner_base])


def _resample(curve: np.ndarray, count: int) -> np.ndarray:
    """``count`` interior points (the poles excluded) spaced by arc length plus turning, so
    that corners and the lip get more samples."""
    seg = np.diff(curve, axis=0)
    length = np.linalg.norm(seg, axis=1)
    ang = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(ang))))
    cost = length + 0.04 * np.concatenate([[0.0], turn])
    cum = np.concatenate([[0.0], np.cumsum(cost)])
    targets = np.linspace(0.0, cum[-1], count + 2)[1:-1]
    return np.stack([np.interp(targets, cum, curve[:, 0]), np.interp(targets, cum, curve[:, 1])], 1)


def lathe(profile: np.ndarray, around: int, bottom_z: float, top_z: float):
    """Vertices and faces of the surface of revolution of ``profile`` (r > 0, (n, 2)), closed by
    one pole on the axis at each end (z = bottom_z before the first ring, top_z after the last)."""
    rings, _ = profile.shape
    th = 2 * np.pi * np.arange(around) / around
    ring_v = np.stack([profile[:, :1] * np.cos(th), profile[:, :1] * np.sin(th),
                       np.repeat(profile[:, 1:2], around, axis=1)], axis=2).reshape(-1, 3)
    v = np.concatenate([[[0.0, 0.0, bottom_z]], ring_v, [[0.0, 0.0, top_z]]])
    top = len(v) - 1
    idx = 1 + np.arange(rings * around).reshape(rings, around)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.zeros(around, int), nxt[0], idx[0]], 1)]
    for k in range(rings - 1):
        a, b, c, d = idx[k], nxt[k], nxt[k + 1], idx[k + 1]
        faces += [np.stack([a, b, c], 1), np.stack([a, c, d], 1)]
    faces.append(np.stack([idx[-1], nxt[-1], np.full(around, top)], 1))
    return v, np.concatenate(faces).astype(np.int32)


@checked_params("scene 'pottery'",
                relief=Real(0.0, WALL / 2, hi_open=True, why="below half the wall"),
                frequency=POSITIVE, octaves=Int(1, 24), seed=SEED, smooth=Bool())
def pottery(relief: float = 0.012, frequency: float = 14.0, octaves: int = 4, seed: int = 3,
            smooth: bool = True) -> Scene:
    """A lathe-made pot of 4,680 base triangles with fBm relief (meta N = 80, the paper's).

    A closed solid: a wall of thickness 0.05 and a bottom of 0.06 (pot height 1). ``relief`` is
    the proven bound of the noise, below half the wall so that the shells of the outer and inner
    walls cannot meet; ``frequency`` in cycles per unit height.
    """
    prof = _resample(_profile_curve(), PROFILE_SAMPLES)
    v, f = lathe(prof, AROUND, 0.0, BOTTOM)
    # Outward winding: the enclosed volume is positive.
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    if np.einsum("ij,ij->i", p0, np.cross(p1, p2)).sum() < 0:
        f = f[:, ::-1].copy()
    n = vertex_normals(v, f)
    gain = 0.5
    terms: list[dict] = [{"type": "noise", "amplitude": fbm_amplitude(relief, octaves, gain),
                          "frequency": float(frequency), "octaves": int(octaves), "gain": gain,
                          "seed": int(seed)}]
    if smooth:
        terms.insert(0, {"type": "smooth"})
    return Scene(
        v, f, n, displacement={"type": "sum", "terms": terms},
        name=(f"pottery-rel{relief:g}-f{frequency:g}-o{int(octaves)}-seed{int(seed)}"
              f"{'-smooth' if smooth else ''}"),
        meta={
            "closed": True,
            "N": DEFAULT_N,
            "camera": frame_camera(v, (0.0, 1.0, -0.45), margin=0.85),
            "light": light_above(v, (2.0, -3.0, 4.0)),
            "reference": numeric_reference("noise relief has no closed form"),
            "inside_point": [0.0, 0.0, BOTTOM / 2],
        },
    )
