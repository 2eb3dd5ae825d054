"""Figure 3 (1-D): a displacement h along the interpolated normal makes a new curve."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import FigureContext
from .style import plt, save_figure

NAME = "fig03_displacement1d"
P0, P1 = np.array([0.0, 0.0]), np.array([2.5, 0.0])
N0 = np.array([-0.45, 1.0]) / np.linalg.norm([-0.45, 1.0])
N1 = np.array([0.35, 1.0]) / np.linalg.norm([0.35, 1.0])


def height(s: np.ndarray) -> np.ndarray:
    """The 1-D displacement h(s), s in [0, 1]."""
    return 0.7 + 0.3 * np.sin(2 * np.pi * 2.5 * s) + 0.1 * np.sin(2 * np.pi * 7 * s)


def displaced(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Base point P(s), normal n(s) = (1-s) n0 + s n1 (not renormalised), S = P + h n."""
    P = (1 - s)[:, None] * P0 + s[:, None] * P1
    n = (1 - s)[:, None] * N0 + s[:, None] * N1
    return P, n, P + height(s)[:, None] * n


def make(ctx: FigureContext) -> list[Path]:
    """Left: h(s). Right: the base segment, normals scaled by h, and the new curve."""
    s = np.linspace(0, 1, 400)
    fig, (a, b) = plt.subplots(1, 2, figsize=(8.0, 3.2), gridspec_kw={"width_ratios": [1, 1.3]})
    a.plot(s, height(s), color="#2ca02c")
    a.set_xlabel("s along the base segment")
    a.set_ylabel("h(s)")
    a.set_ylim(0, 1.2)
    a.set_title("the displacement h")

    P, n, S = displaced(s)
    for i in range(0, len(s), 16):
        b.plot([P[i, 0], S[i, 0]], [P[i, 1], S[i, 1]], color="0.6", lw=0.8)
    for p, nn, lab in ((P0, N0, "$n_0$"), (P1, N1, "$n_1$")):
        b.annotate("", xy=p + 1.25 * nn, xytext=p,
                   arrowprops={"arrowstyle": "-|>", "color": "#1f77b4", "lw": 1.5})
        b.plot(*(p + 1.45 * nn), alpha=0.0)   # keep the arrow inside the autoscaled limits
        b.text(*(p + 1.3 * nn), lab, color="#1f77b4", ha="center", va="bottom")
    b.plot([P0[0], P1[0]], [P0[1], P1[1]], "o-", color="k", lw=1.5, label="base P(s)")
    b.plot(S[:, 0], S[:, 1], color="#2ca02c", lw=2.0, label="S(s) = P(s) + h(s) n(s)")
    b.plot([], [], color="0.6", lw=0.8, label="h(s) n(s)")
    b.text(*(P0 - [0.05, 0.12]), "$p_0$", ha="right", va="top")
    b.text(*(P1 + [0.05, -0.12]), "$p_1$", ha="left", va="top")
    b.set_aspect("equal")
    b.set_axis_off()
    b.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, frameon=False)
    b.set_title("displacing along the interpolated normal\nmakes a new curve", pad=14)
    return save_figure(fig, NAME, ctx)
