"""Figure 4: the icosahedron pushed to a sphere at N = 1, 4, 100, rendered by ``direct``."""

from __future__ import annotations

from pathlib import Path

from .common import FigureContext, render_levels

NAME = "fig04_sphere_levels"
LEVELS = (1, 4, 100)


def make(ctx: FigureContext) -> list[Path]:
    """Three ``direct`` renders of ``icosphere`` at N = 1, 4, 100."""
    return render_levels(ctx, NAME, "icosphere", LEVELS,
                         "Icosahedron pushed to a sphere (direct)")
