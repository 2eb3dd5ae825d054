"""Figure 10: the ``terrain`` scene with adaptive per-face N (up to 3,162), traced with ``hier``
at 640x480 with direct light and shadows, with the paper's memory caption."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from ..units import human_bytes
from .common import (
    FigureContext,
    bytes_per_micro_triangle,
    human_count,
    render_scene,
    require_method,
    require_scene,
)

NAME = "fig10_terrain"
METHOD = "hier"
WIDTH, HEIGHT = 640, 480


def make(ctx: FigureContext) -> list[Path]:
    """Render ``terrain`` with ``hier`` at its ``meta["N_per_face"]`` levels, one sample per
    pixel, direct light and shadows (no ambient occlusion)."""
    from .style import plt, save_figure

    require_method(NAME, METHOD)
    scene = require_scene(NAME, "terrain")
    if "N_per_face" not in scene.meta:
        raise ValueError(f"{NAME}: scene {scene.name!r} has no meta['N_per_face']")
    levels = np.asarray(scene.meta["N_per_face"])
    # Cost, measured on the 2-core VM with 2 threads: hier's build evaluates 6.0e7 level-N grid
    # heights (10-octave noise, about 18 s of CPU, nearly all of it the evaluator), the 307,200
    # primary and about 195,000 shadow rays take about 4 s of CPU; the whole figure 18 s wall
    # (33 s CPU, 330 MB peak RSS) on a quiet machine, 90 s when it was shared and loaded.
    img, info = render_scene(ctx, scene, METHOD, levels, WIDTH, HEIGHT, 1, "shade")
    bpt, source = bytes_per_micro_triangle(ctx)
    caption = (
        f"{scene.num_faces:,} base triangles, {human_count(info.micro_triangles)} micro-"
        f"triangles represented; {METHOD} used {human_bytes(info.memory_bytes)}; storing them "
        f"would need {human_bytes(info.micro_triangles * bpt)} ({source}).")
    # Wrapped here, not by matplotlib (whose wrap cuts text at the figure's edge), with room
    # below the image for every line.
    lines = textwrap.wrap(caption, 88)
    img_h, cap_h, title_h = 6.4 * HEIGHT / WIDTH, 0.2 + 0.16 * len(lines), 0.4
    H = img_h + cap_h + title_h
    fig = plt.figure(figsize=(6.4, H))
    ax = fig.add_axes((0, cap_h / H, 1, img_h / H))
    ax.imshow(img)
    ax.set_axis_off()
    ax.set_title(f"Terrain, {METHOD}, adaptive N = {int(levels.min())}..{int(levels.max()):,}, "
                 f"{WIDTH}x{HEIGHT} with shadows")
    fig.text(0.5, cap_h / H / 2, "\n".join(lines), ha="center", va="center", fontsize=8)
    ctx.notes.append(f"{NAME}: {caption}")
    return save_figure(fig, NAME, ctx)
