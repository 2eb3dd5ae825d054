"""Figure 8: the icosahedron with the smoothing displacement only, at N = 1, 4, 100."""

from __future__ import annotations

from pathlib import Path

from .common import FigureContext, render_row, require_method, require_scene

NAME = "fig08_smooth_levels"
LEVELS = (1, 4, 100)


def make(ctx: FigureContext) -> list[Path]:
    """Three ``direct`` renders of ``icosphere-smooth`` at N = 1, 4, 100."""
    require_method(NAME, "direct")
    scene = require_scene(NAME, "icosphere-smooth")
    return render_row(ctx, NAME, scene, "direct", LEVELS,
                      "Icosahedron with smoothing only (direct)")
