"""Figure 10: the ``terrain`` scene with adaptive per-face N (up to 3,162), traced with ``hier``
at 640x480 with direct light and shadows, with the paper's memory caption."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import FigureContext, render_with_caption, require_method, require_scene

NAME = "fig10_terrain"
METHOD = "hier"
WIDTH, HEIGHT = 640, 480


def make(ctx: FigureContext) -> list[Path]:
    """Render ``terrain`` with ``hier`` at its ``meta["N_per_face"]`` levels, one sample per
    pixel, direct light and shadows (no ambient occlusion)."""
    require_method(NAME, METHOD)
    scene = require_scene(NAME, "terrain")
    if "N_per_face" not in scene.meta:
        raise ValueError(f"{NAME}: scene {scene.name!r} has no meta['N_per_face']")
    levels = np.asarray(scene.meta["N_per_face"])
    # Cost, measured on the 2-core VM with 2 threads: hier's build evaluates 6.0e7 level-N grid
    # heights (10-octave noise, about 18 s of CPU, nearly all of it the evaluator), the 307,200
    # primary and about 195,000 shadow rays take about 4 s of CPU; the whole figure 18 s wall
    # (33 s CPU, 330 MB peak RSS) on a quiet machine, 90 s when it was shared and loaded.
    title = (f"Terrain, {METHOD}, adaptive N = {int(levels.min())}..{int(levels.max()):,}, "
             f"{WIDTH}x{HEIGHT} with shadows")
    return render_with_caption(ctx, NAME, scene, levels, title, WIDTH, HEIGHT, 1, "shade",
                               method=METHOD)
