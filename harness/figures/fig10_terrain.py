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
    w = ctx.width * 3 // 2
    return render_with_caption(
        ctx, NAME, scene, levels,
        f"Terrain, direct, adaptive N = {int(levels.min())}..{int(levels.max()):,}",
        w, ctx.height, max(1, ctx.spp // 2))
