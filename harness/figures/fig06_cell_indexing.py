"""Figure 6: the (i, j, k) labels of the cells for N = 2 and N = 3 (the project's convention).

A lower cell (i, j, k), i + j + k = N - 1, has corners (i+1, j, k), (i, j+1, k), (i, j, k+1);
an upper cell, i + j + k = N - 2, has corners (i, j+1, k+1), (i+1, j, k+1), (i+1, j+1, k).
Grid point (i, j, k) has barycentrics (a, b, c) = (i, j, k) / N.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Polygon

from .common import FigureContext
from .style import plt, save_figure

NAME = "fig06_cell_indexing"
Cell = tuple[str, tuple[int, int, int], list[tuple[int, int, int]]]
# The base triangle drawn equilateral: p0 (a = 1), p1 (b = 1), p2 (c = 1).
CORNERS_2D = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 3 ** 0.5 / 2]])


def cell_corners(N: int) -> list[Cell]:
    """Every cell at level N: ("lower" | "upper", (i, j, k), its three corner grid points)."""
    out: list[Cell] = []
    for i in range(N):
        for j in range(N - i):
            k = N - 1 - i - j
            out.append(("lower", (i, j, k), [(i + 1, j, k), (i, j + 1, k), (i, j, k + 1)]))
    for i in range(N - 1):
        for j in range(N - 1 - i):
            k = N - 2 - i - j
            out.append(("upper", (i, j, k),
                        [(i, j + 1, k + 1), (i + 1, j, k + 1), (i + 1, j + 1, k)]))
    return out


def to_2d(ijk: tuple[int, int, int] | np.ndarray, N: int) -> np.ndarray:
    """Drawing position of grid point (i, j, k) (or barycentrics x N)."""
    return np.asarray(ijk, np.float64) / N @ CORNERS_2D


def _panel(ax: plt.Axes, N: int) -> None:
    for kind, ijk, corners in cell_corners(N):
        xy = np.array([to_2d(c, N) for c in corners])
        ax.add_patch(Polygon(xy, closed=True, ec="k", lw=1.0,
                             fc="#c6dbef" if kind == "lower" else "#fdd0a2"))
        c = xy.mean(axis=0)
        # Small cells (N = 3) get a lighter, smaller label that stays inside the cell.
        ax.text(*c, "({},{},{})".format(*ijk), ha="center", va="center",
                fontsize=9.5 if N == 2 else 7.5, fontweight="bold" if N == 2 else "semibold")
    for i in range(N + 1):
        for j in range(N + 1 - i):
            g = (i, j, N - i - j)
            x = to_2d(g, N)
            ax.plot(*x, "o", color="0.3", ms=3)
            if min(g) == 0:   # on the boundary: label outside the triangle
                off = x - CORNERS_2D.mean(axis=0)
                off = 0.065 * off / np.linalg.norm(off)
            else:             # interior: just below the point, clear of the cell labels
                off = np.array([0.0, -0.035])
            ax.text(*(x + off), "{}{}{}".format(*g), fontsize=6.5, color="0.35",
                    ha="center", va="center",
                    bbox={"fc": "white", "ec": "none", "pad": 0.3, "alpha": 0.85})
    for v, lab in zip(CORNERS_2D, ("$p_0$ (a=1)", "$p_1$ (b=1)", "$p_2$ (c=1)"), strict=True):
        off = v - CORNERS_2D.mean(axis=0)
        ax.text(*(v + 0.3 * off), lab, ha="center", va="center", fontsize=9)
    ax.set_title(f"N = {N}: {N * (N + 1) // 2} lower + {N * (N - 1) // 2} upper cells")
    ax.set_xlim(-0.3, 1.3)
    ax.set_ylim(-0.2, 1.07)
    ax.set_aspect("equal")
    ax.set_axis_off()


def make(ctx: FigureContext) -> list[Path]:
    """Two panels, N = 2 and N = 3, every cell labelled (i, j, k), grid points ijk in grey."""
    # The N = 3 panel is drawn larger: its cells are a third of the triangle's side.
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 4.6), gridspec_kw={"width_ratios": [1, 1.45]})
    for ax, N in zip(axes, (2, 3), strict=True):
        _panel(ax, N)
    fig.legend(handles=[Polygon([[0, 0]], fc="#c6dbef", ec="k", label="lower: i+j+k = N-1"),
                        Polygon([[0, 0]], fc="#fdd0a2", ec="k", label="upper: i+j+k = N-2"),
                        plt.Line2D([], [], marker="o", ls="", color="0.3", ms=3,
                                   label="grid point ijk = (a, b, c) N")],
               loc="lower center", ncol=3, frameon=False, bbox_to_anchor=(0.5, 0.06))
    fig.suptitle("Cell indexing: (i, j, k) = floor(aN, bN, cN), clamped to N-1")
    return save_figure(fig, NAME, ctx)
