"""Figure 2 (2-D): points with normals partition space into cells; a ray visits them in order.

A polyline of base points p_i with normals n_i; the segments p_i + h n_i, h in [h_lo, h_hi],
are the walls, and consecutive walls bound a cell (a column). The ray's cells are found by
point-in-cell tests along it, and shaded in the order it enters them, up to its first hit on
the displaced curve S = P + h n.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Polygon
from matplotlib.path import Path as MplPath

from .common import FigureContext
from .style import plt, save_figure

NAME = "fig02_cells2d"
H_LO, H_HI = -0.35, 1.25


def base_points(n: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """Base points on a gentle arc and their (tilted, unit) normals."""
    x = np.linspace(0.0, 8.0, n)
    p = np.stack([x, 0.5 * np.sin(x / 8.0 * np.pi)], axis=1)
    tang = np.gradient(p, axis=0)
    nrm = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    tilt = 0.25 * np.sin(np.arange(n) * 1.7)    # normals need not be perpendicular
    c, s = np.cos(tilt), np.sin(tilt)
    nrm = np.stack([c * nrm[:, 0] - s * nrm[:, 1], s * nrm[:, 0] + c * nrm[:, 1]], axis=1)
    return p, nrm


def cells(p: np.ndarray, n: np.ndarray) -> list[np.ndarray]:
    """Cell i: the quad between walls i and i+1."""
    return [np.array([p[i] + H_LO * n[i], p[i + 1] + H_LO * n[i + 1],
                      p[i + 1] + H_HI * n[i + 1], p[i] + H_HI * n[i]])
            for i in range(len(p) - 1)]


def displaced_curve(p: np.ndarray, n: np.ndarray, samples: int = 40) -> np.ndarray:
    """S = P + h n along each segment, P and n interpolated linearly (n not renormalised)."""
    out = []
    for i in range(len(p) - 1):
        s = np.linspace(0, 1, samples, endpoint=i == len(p) - 2)[:, None]
        u = (i + s[:, 0]) / (len(p) - 1)
        h = 0.4 + 0.22 * np.sin(u * 23.0) + 0.1 * np.cos(u * 51.0)
        P = (1 - s) * p[i] + s * p[i + 1]
        N = (1 - s) * n[i] + s * n[i + 1]
        out.append(P + h[:, None] * N)
    return np.concatenate(out)


def visited_cells(quads: list[np.ndarray], o: np.ndarray, d: np.ndarray,
                  t_end: float) -> list[int]:
    """Indices of the cells containing ray points for t in [0, t_end], in order of entry."""
    paths = [MplPath(q) for q in quads]
    order: list[int] = []
    for t in np.linspace(0.0, t_end, 4000):
        x = o + t * d
        for i, path in enumerate(paths):
            if path.contains_point(x) and (not order or order[-1] != i):
                order.append(i)
    return order


def first_hit(curve: np.ndarray, o: np.ndarray, d: np.ndarray) -> float:
    """Smallest t > 0 where the ray crosses the polyline ``curve``."""
    best = np.inf
    for a, b in zip(curve[:-1], curve[1:], strict=True):
        m = np.array([d, a - b]).T
        if abs(np.linalg.det(m)) < 1e-12:
            continue
        t, s = np.linalg.solve(m, a - o)
        if 0 <= s <= 1 and 0 < t < best:
            best = t
    return best


def make(ctx: FigureContext) -> list[Path]:
    """Draw the walls, cells, displaced curve and the ray's visited cells in order."""
    p, n = base_points()
    quads = cells(p, n)
    curve = displaced_curve(p, n)
    o = np.array([-0.3, 1.8])
    d = np.array([1.0, -0.2])
    d /= np.linalg.norm(d)
    t_hit = first_hit(curve, o, d)
    order = visited_cells(quads, o, d, t_hit)

    fig, ax = plt.subplots(figsize=(7.0, 3.8))
    cmap = plt.get_cmap("YlOrRd")
    for q in quads:
        ax.add_patch(Polygon(q, closed=True, fill=False, lw=0.0))
    for rank, i in enumerate(order):
        ax.add_patch(Polygon(quads[i], closed=True, lw=0, alpha=0.8,
                             color=cmap(0.25 + 0.6 * rank / max(1, len(order) - 1))))
        c = quads[i].mean(axis=0)
        ax.text(c[0], c[1] - 0.55, str(rank + 1), ha="center", va="center", fontsize=10,
                fontweight="bold")
    for i in range(len(p)):
        lo, hi = p[i] + H_LO * n[i], p[i] + H_HI * n[i]
        ax.plot([lo[0], hi[0]], [lo[1], hi[1]], color="0.35", lw=1.0)
        ax.annotate("", xy=p[i] + 0.55 * n[i], xytext=p[i],
                    arrowprops={"arrowstyle": "->", "color": "#1f77b4", "lw": 1.3})
    ax.plot(p[:, 0], p[:, 1], "o-", color="k", ms=4, lw=1.0, label="base points $p_i$")
    lo = p + H_LO * n
    hi = p + H_HI * n
    ax.plot(lo[:, 0], lo[:, 1], "--", color="0.5", lw=0.8)
    ax.plot(hi[:, 0], hi[:, 1], "--", color="0.5", lw=0.8, label="bounds $h_{lo}, h_{hi}$")
    ax.plot(curve[:, 0], curve[:, 1], color="#2ca02c", lw=1.6, label="displaced curve")
    end = o + min(t_hit, 12.0) * d
    ax.annotate("", xy=end, xytext=o,
                arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 1.6})
    ax.plot(*end, marker="*", ms=12, color="k", label="first hit")
    ax.text(*(o + [0.05, -0.28]), "ray", fontsize=9)
    ax.plot([], [], color="#1f77b4", label="normals $n_i$")
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.legend(loc="lower right", ncol=3, frameon=False, fontsize=7.5,
              bbox_to_anchor=(1.0, -0.12))
    ax.set_title("Points with normals partition space into cells; "
                 f"the ray visits {len(order)} of them in order", pad=12)
    return save_figure(fig, NAME, ctx)
