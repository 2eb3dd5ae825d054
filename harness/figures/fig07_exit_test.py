"""Figure 7: the exit test. A ray entered a cell across edge a-b; it leaves across a-c or b-c,
decided by the side of the line through c along n_c on which it passes: the sign of
det(n_c, o - c, d) = n_c . ((o - c) x d) = sigma(c), with sigma(x) = n_x . (d x (x - o)).

Drawn looking along n_c, the line through c along n_c is the single point c, so the 3-D test
is exactly "which side of the projected ray c lies on". The decisions written on the figure
are computed from the 3-D vectors, not read off the drawing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Polygon

from .common import FigureContext
from .style import plt, save_figure

NAME = "fig07_exit_test"
A = np.array([0.0, 0.0, 0.0])
B = np.array([2.0, 0.0, 0.0])
N_A = np.array([-0.15, -0.1, 1.0])
N_B = np.array([0.12, -0.12, 1.0])
N_C = np.array([0.05, 0.18, 1.0])


def sigma(x: np.ndarray, n: np.ndarray, o: np.ndarray, d: np.ndarray) -> float:
    """Side of the line through x along n on which the ray (o, d) passes."""
    return float(np.dot(n, np.cross(d, x - o)))


def exit_edge(a: np.ndarray, b: np.ndarray, c: np.ndarray, o: np.ndarray,
              d: np.ndarray) -> str:
    """The edge the ray leaves by, given it entered across a-b: the one with mixed signs.

    sigma = 0 counts as + (the project's tie rule).
    """
    sa, sb, sc = (sigma(x, n, o, d) >= 0 for x, n in ((a, N_A), (b, N_B), (c, N_C)))
    if sa == sb:
        raise ValueError("exit_edge: the ray does not cross edge a-b")
    return "b-c" if sc == sa else "a-c"


def _view_basis(n: np.ndarray) -> np.ndarray:
    z = n / np.linalg.norm(n)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x)])


def _panel(ax: plt.Axes, c: np.ndarray, o: np.ndarray, d: np.ndarray) -> None:
    V = _view_basis(N_C)

    def pr(x: np.ndarray) -> np.ndarray:
        return V @ x

    a2, b2, c2 = pr(A), pr(B), pr(c)
    det = float(np.linalg.det(np.array([N_C, o - c, d])))
    edge = exit_edge(A, B, c, o, d)
    ax.add_patch(Polygon([a2, b2, c2], closed=True, fc="#deebf7", ec="0.3", lw=1.0))
    # The neighbour across the exit edge: reflect the far corner through that edge.
    far, keep = (A, (B, c)) if edge == "b-c" else (B, (A, c))
    ghost = pr(keep[0]) + pr(keep[1]) - pr(far)
    ax.add_patch(Polygon([pr(keep[0]), pr(keep[1]), ghost], closed=True, fc="#f0f0f0",
                         ec="0.6", lw=0.8, ls="--"))
    ax.plot(*np.array([a2, b2]).T, color="#2ca02c", lw=3, label="entry edge a-b")
    ex = np.array([pr(keep[0]), pr(keep[1])])
    ax.plot(*ex.T, color="#d62728", lw=3, label=f"exit edge {edge}")
    for x, lab in ((A, "a"), (B, "b")):
        ax.text(*(pr(x) + [-0.1, -0.12]), lab, fontsize=12, ha="center")
    ax.plot(*c2, "o", ms=9, mfc="white", mec="#1f77b4", mew=2)
    ax.plot(*c2, ".", ms=4, color="#1f77b4")
    ax.text(*(c2 + [0.0, 0.14]), "c", fontsize=12, ha="center")
    ts = np.linspace(-8, 8, 2)
    line = np.array([pr(o + t * d) for t in ts])
    ax.plot(*line.T, color="k", lw=0.6, alpha=0.4)
    # The ray's projected path across the cell, as an arrow.
    t0 = np.dot(pr(A) - pr(o), pr(d)) / np.dot(pr(d), pr(d))
    p0, p1 = pr(o + (t0 - 0.7) * d), pr(o + (t0 + 1.75) * d)
    ax.annotate("", xy=p1, xytext=p0, arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 1.6})
    ax.text(*(p0 + [-0.12, 0.1]), "ray", fontsize=9, ha="right")
    sign = "> 0" if det > 0 else "< 0"
    ax.set_title(f"det($n_c$, o - c, d) = {det:+.2f} {sign}\n"
                 f"c lies {'left' if det > 0 else 'right'} of the ray: exit across {edge}")
    ax.legend(loc="lower center", frameon=False, ncol=2, bbox_to_anchor=(0.5, -0.08))
    ax.set_aspect("equal")
    ax.set_xlim(-0.9, 3.3)
    ax.set_ylim(-1.0, 2.6)
    ax.set_axis_off()


def make(ctx: FigureContext) -> list[Path]:
    """Two cells, the same entering ray, c on either side: the two outcomes of the test."""
    fig, axes = plt.subplots(1, 2, figsize=(8.4, 4.6))
    d = np.array([0.1, 1.0, -0.25])
    o = np.array([1.0, -1.5, 0.6])
    for ax, c in zip(axes, (np.array([0.45, 1.7, 0.0]), np.array([1.9, 1.7, 0.0])),
                     strict=True):
        _panel(ax, c, o, d)
    fig.suptitle("The exit test: on which side of the line through c along $n_c$ the ray "
                 "passes\n(seen along $n_c$, so that line is the point c)")
    return save_figure(fig, NAME, ctx)
