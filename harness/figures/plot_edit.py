"""plot_edit: edit latency (issue 25), ``Method.update`` time against the edited share of the
texture's uv area, one line per method, with each method's fresh ``prepare`` on the same
edited scene dashed; one panel per scene. Read from ``<results>/edit_full.csv`` (the paper
suite's table) or else ``<results>/edit.csv`` (the default suite's slice), which
``harness/tools/edit.py`` writes; edits that are not texture rectangles (amplitude, seed) are
drawn at share 1 as open markers. Rows not drawn are counted under the figure."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pandas as pd

from .common import FigureContext, ResultsMissing
from .layout import (
    finish_axes,
    fit_legend,
    legend_entries,
    note_width,
    panel_grid,
    short,
)
from .style import method_color, save_figure

NAME = "plot_edit"


def edit_csv(results_dir: Path) -> Path:
    """The edit table the plot reads: the full one if present, else the default slice."""
    for name in ("edit_full.csv", "edit.csv"):
        p = Path(results_dir) / name
        if p.exists():
            return p
    raise ResultsMissing(f"{NAME}: neither edit_full.csv nor edit.csv in {results_dir}; run "
                         "`make bench` (its `edit` tool) or `python -m "
                         "dispbench.harness.tools.edit --out <results>/edit.md` first")


def make(ctx: FigureContext) -> list[Path]:
    """update_s against the edited uv share (log-log), per scene; prepare_s dashed."""
    path = edit_csv(ctx.results_dir)
    df = pd.read_csv(path)
    need = {"scene", "method", "edit", "fraction", "update_s", "prepare_s"}
    if df.empty or not need <= set(df.columns):
        raise ResultsMissing(f"{NAME}: {path} has no rows with columns {sorted(need)}")
    ok = df[(df["update_s"] > 0) & (df["prepare_s"] > 0)]
    dropped = len(df) - len(ok)
    scenes = sorted(ok["scene"].unique())
    fig, axes = panel_grid([(s,) for s in scenes])
    for ax, scene in zip(axes, scenes, strict=False):
        sub = ok[ok["scene"] == scene]
        for method, g in sub.groupby("method"):
            color = method_color(str(method))
            tex = g[g["edit"].str.startswith("texture")].sort_values("fraction")
            other = g[~g["edit"].str.startswith("texture")]
            if not tex.empty:
                ax.plot(tex["fraction"], tex["update_s"], "o-", color=color, label=str(method))
                ax.plot(tex["fraction"], tex["prepare_s"], "--", color=color, alpha=0.6)
            if not other.empty:
                ax.plot(other["fraction"], other["update_s"], "s", mfc="none", color=color,
                        label=None if not tex.empty else str(method))
        finish_axes(ax, short(str(scene)), "edited share of the uv area", "seconds")
        # A share is at most 1: no axis past it (a scene with whole-scene edits only would
        # otherwise be drawn on a decade either side of 1).
        ax.set_xlim(float(sub["fraction"].min()) / 1.5, 1.5)
    text = f"Drawn: {len(ok)} of {len(df)} rows of {path.name}"
    if dropped:
        text += f"; not drawn: {dropped} with no positive time (log axis)"
    text += ("; open squares: amplitude / seed edits (every face); dashed: a fresh prepare "
             "on the edited scene")
    handles, labels = legend_entries(axes)
    fit_legend(fig, handles, labels, textwrap.fill(text, note_width(fig)))
    ctx.rows_read[NAME] = len(df)
    return save_figure(fig, NAME, ctx)
