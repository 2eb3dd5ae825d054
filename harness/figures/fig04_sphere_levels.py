"""Figure 4: the icosahedron pushed to a sphere at N = 1, 4, 100, rendered by ``direct``."""

from __future__ import annotations

from pathlib import Path

from .common import FigureContext, render_row, require_method, require_scene

NAME = "fig04_sphere_levels"
LEVELS = (1, 4, 100)


def make(ctx: FigureContext) -> list[Path]:
    """Three ``direct`` renders of ``icosphere`` at N = 1, 4, 100."""
    require_method(NAME, "direct")
    scene = require_scene(NAME, "icosphere")
    return render_row(ctx, NAME, scene, "direct", LEVELS,
                      "Icosahedron pushed to a sphere (direct)")
