"""Figure 1: the icosahedron with high-frequency displacement and smoothing (``bumpy``)."""

from __future__ import annotations

from pathlib import Path

from .common import FigureContext, render_scene, require_method, require_scene
from .style import plt, save_figure

NAME = "fig01_bumpy"


def make(ctx: FigureContext) -> list[Path]:
    """Render the ``bumpy`` scene with ``direct`` at its ``meta["N"]`` (default 64)."""
    require_method(NAME, "direct")
    scene = require_scene(NAME, "bumpy")
    N = int(scene.meta.get("N", 64))
    img, info = render_scene(ctx, scene, "direct", N)
    fig, ax = plt.subplots(figsize=(4.0, 4.3))
    ax.imshow(img)
    ax.set_axis_off()
    ax.set_title(f"Displaced icosahedron with smoothing, direct, N = {N}")
    return save_figure(fig, NAME, ctx)
