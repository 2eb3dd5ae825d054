"""Figure 9: the ``pottery`` scene at N = 80, with the paper's memory caption."""

from __future__ import annotations

from pathlib import Path

from .common import FigureContext, render_with_caption, require_method, require_scene

NAME = "fig09_pottery"


def make(ctx: FigureContext) -> list[Path]:
    """Render ``pottery`` with ``direct`` at its ``meta["N"]`` (the paper's 80)."""
    require_method(NAME, "direct")
    scene = require_scene(NAME, "pottery")
    N = int(scene.meta.get("N", 80))
    w = ctx.width * 3 // 2
    return render_with_caption(ctx, NAME, scene, N, f"Pottery, direct, N = {N}",
                               w, ctx.height, max(1, ctx.spp // 2))
