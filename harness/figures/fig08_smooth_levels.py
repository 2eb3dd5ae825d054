"""Figure 8: the icosahedron with the smoothing displacement only, at N = 1, 4, 100."""

from __future__ import annotations

from pathlib import Path

from .common import FigureContext, render_levels

NAME = "fig08_smooth_levels"
LEVELS = (1, 4, 100)


def make(ctx: FigureContext) -> list[Path]:
    """Three ``direct`` renders of ``icosphere-smooth`` at N = 1, 4, 100."""
    return render_levels(ctx, NAME, "icosphere-smooth", LEVELS,
                         "Icosahedron with smoothing only (direct)")
