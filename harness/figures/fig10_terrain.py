"""Figure 10: the ``terrain`` scene with adaptive per-face N (up to 3,162), with the caption."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import FigureContext, render_with_caption, require_method, require_scene

NAME = "fig10_terrain"


def make(ctx: FigureContext) -> list[Path]:
    """Render ``terrain`` with ``direct`` at its ``meta["N_per_face"]`` levels."""
    require_method(NAME, "direct")
    scene = require_scene(NAME, "terrain")
    if "N_per_face" not in scene.meta:
        raise ValueError(f"{NAME}: scene {scene.name!r} has no meta['N_per_face']")
    levels = np.asarray(scene.meta["N_per_face"])
    # The eye sits inside the terrain's shells, so its nearly horizontal rays walk about 10^4
    # cells each (1.7 ms per ray per thread measured): one pass with direct light and shadows,
    # no ambient occlusion, keeps the figure within the make-figures budget.
    return render_with_caption(
        ctx, NAME, scene, levels,
        f"Terrain, direct, adaptive N = {int(levels.min())}..{int(levels.max()):,}",
        ctx.width, ctx.height * 3 // 4, 1, mode="shade")
