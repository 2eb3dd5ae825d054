"""Figure 5 (3-D): a base triangle, its 4 micro-triangles at N = 2, inside the shell.

One face of the icosahedron, displaced onto its sphere by the project's own evaluator
(``Scene.heights``) and bounded by the project's own per-face bounds (``Scene.h_lo/h_hi``):
the shell is the maximum-displacement volume with caps p_i + h n_i, h in {h_lo, h_hi}, and
bilinear sides.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from ...datasets import Scene, grid_barycentrics
from .common import FigureContext
from .fig06_cell_indexing import cell_corners
from .style import plt, save_figure

NAME = "fig05_shell3d"
LEVEL = 2
VIEW = (30.0, -75.0)   # elevation, azimuth in degrees


def one_face_scene(offset: float = -0.12) -> Scene:
    """One icosahedron face (unit-sphere vertices, radial normals) displaced onto its sphere
    plus a constant ``offset``, so that the micro-surface crosses the base triangle."""
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [0, 1, t]], np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return Scene(v, [[0, 2, 1]], v.copy(), displacement={"type": "sum", "terms": [
                     {"type": "sphere", "radius": 1.0},
                     {"type": "constant", "value": offset}]},
                 name="fig05-face")


def _frame(sc: Scene) -> np.ndarray:
    # Rotation taking the face normal to +z, so the drawing stands upright.
    p = sc.vertices[sc.faces[0]]
    z = np.cross(p[1] - p[0], p[2] - p[0])
    z /= np.linalg.norm(z)
    x = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    return np.stack([x, np.cross(z, x), z])


def micro_points(sc: Scene, N: int) -> dict[tuple[int, int, int], np.ndarray]:
    """Displaced grid points S = P + h n at level N, keyed by (i, j, k)."""
    g = grid_barycentrics(N)
    f = sc.faces[0]
    P = g @ sc.vertices[f]
    n = g @ sc.normals[f]          # interpolated, not renormalised
    h = sc.heights(np.zeros(len(g), np.int32), g)
    S = P + h[:, None] * n
    return {tuple(int(x) for x in np.rint(b * N)): s for b, s in zip(g, S, strict=True)}


def make(ctx: FigureContext) -> list[Path]:
    """Draw the shell's caps and sides, the base triangle, normals and the micro-triangles."""
    sc = one_face_scene()
    R = _frame(sc)
    f = sc.faces[0]
    p, n = sc.vertices[f], sc.normals[f]
    lo, hi = float(sc.h_lo[0]), float(sc.h_hi[0])
    org = p.mean(axis=0)

    def to_view(x: np.ndarray) -> np.ndarray:
        return (np.atleast_2d(x) - org) @ R.T

    fig = plt.figure(figsize=(6.4, 4.6))
    ax = fig.add_subplot(projection="3d")
    cap_lo, cap_hi = to_view(p + lo * n), to_view(p + hi * n)
    ax.add_collection3d(Poly3DCollection([cap_lo, cap_hi], facecolor="#9ecae1", alpha=0.22,
                                         edgecolor="#3182bd", lw=0.8))
    u = np.linspace(0, 1, 8)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        U, Hh = np.meshgrid(u, np.linspace(lo, hi, 2))
        pts = ((1 - U)[..., None] * p[a] + U[..., None] * p[b]
               + Hh[..., None] * ((1 - U)[..., None] * n[a] + U[..., None] * n[b]))
        v = to_view(pts.reshape(-1, 3)).reshape(pts.shape)
        ax.plot_surface(v[..., 0], v[..., 1], v[..., 2], color="#9ecae1", alpha=0.15,
                        lw=0, shade=False)
    for i in range(3):
        seg = to_view(np.array([p[i] + lo * n[i], p[i] + hi * n[i]]))
        ax.plot(*seg.T, color="#3182bd", lw=0.9)
    base = to_view(p)
    ax.add_collection3d(Poly3DCollection([base], facecolor="0.6", alpha=0.35, edgecolor="k",
                                         lw=1.6, linestyle="--"))
    centre = base.mean(axis=0)
    for i in range(3):
        a = to_view(p[i])[0]
        d = (R @ n[i]) * 0.35
        ax.quiver(*a, *d, color="k", lw=1.0, arrow_length_ratio=0.25)
        # Outward from the triangle and below its lower cap, on a white patch, so that no
        # micro-triangle covers the label.
        out = (a - centre) / np.linalg.norm(a - centre)
        ax.text(*(a + 0.16 * out - 0.12 * (R @ n[i])), f"$p_{i}$", fontsize=11, zorder=20,
                ha="center", va="center",
                bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "none", "pad": 1.0})
    S = micro_points(sc, LEVEL)
    colors = ["#fd8d3c", "#74c476", "#9e9ac8", "#fdd049"]
    tris = [to_view(np.array([S[c] for c in corners]))
            for _, _, corners in cell_corners(LEVEL)]
    ax.add_collection3d(Poly3DCollection(tris, facecolor=colors[:len(tris)], alpha=0.85,
                                         edgecolor="k", lw=0.9))
    tips = to_view(p + 0.38 * n / np.linalg.norm(n, axis=1, keepdims=True))
    allp = np.concatenate([cap_lo, cap_hi, base, tips])
    lo3, hi3 = allp.min(axis=0), allp.max(axis=0)
    for setlim, c in ((ax.set_xlim, 0), (ax.set_ylim, 1), (ax.set_zlim, 2)):
        setlim(lo3[c], hi3[c])
    ax.set_box_aspect(tuple(hi3 - lo3), zoom=1.0)   # true proportions, no empty cube
    ax.view_init(elev=VIEW[0], azim=VIEW[1])
    ax.set_axis_off()
    ax.set_title(f"Base triangle (dashed), its {len(tris)} micro-triangles at N = {LEVEL}, "
                 f"inside the\nmaximum-displacement shell (h in [{lo:.3f}, {hi:.3f}], blue)")
    return save_figure(fig, NAME, ctx)
