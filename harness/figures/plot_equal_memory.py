"""plot_equal_memory: image error at equal memory (issue 25), one page per scene: shading and
depth RMSE against the memory budget (log axis, IEC units), one line per method and strategy
(uniform N solid, ``N="screen"`` dashed), and beside the plots the shading images the tool
saved (methods by row, budgets by column) with the reference's. Read from
``<results>/equal_memory.csv`` and the PNGs it names, which
``harness/tools/equal_memory.py`` writes (the paper suite's ``equal_memory`` tool); the
figure never reruns the experiment. Rows not drawn are counted under the figure."""

from __future__ import annotations

import textwrap
from collections import Counter
from pathlib import Path

import matplotlib.image as mpimg
import pandas as pd

from ..units import human_bytes
from .common import FigureContext, ResultsMissing
from .layout import (
    MAX_WIDTH_IN,
    finish_axes,
    fit_legend,
    legend_entries,
    note_width,
    save_pages,
    short,
)
from .style import method_color, plt

NAME = "plot_equal_memory"
CSV = "equal_memory.csv"
MIB = 2 ** 20
NEED = ("scene", "budget_mib", "method", "strategy", "N", "max_level", "measured_bytes",
        "fits", "depth_rmse", "shade_rmse", "image", "width", "height")
_STRATEGY = {"uniform": ("o", "-"), "screen": ("s", "--")}
# The plots' column against the images' (per image column).
PLOT_W, IMAGE_W = 3.6, 2.2


def load(results_dir: Path) -> pd.DataFrame:
    """The tool's table; ResultsMissing naming how to make it."""
    path = Path(results_dir) / CSV
    if not path.exists():
        raise ResultsMissing(f"{NAME}: {path} not found; run `make bench SUITE=paper` (its "
                             "`equal_memory` tool) or `python -m "
                             "dispbench.harness.tools.equal_memory --out "
                             f"{Path(results_dir) / 'equal_memory.md'}` first")
    df = pd.read_csv(path)
    missing = [c for c in NEED if c not in df.columns]
    if df.empty or missing:
        raise ResultsMissing(f"{NAME}: {path} has no rows, or lacks columns {missing}")
    for c in ("budget_mib", "measured_bytes", "depth_rmse", "shade_rmse", "max_level"):
        df[c] = pd.to_numeric(df[c], errors="coerce")
    df["image"] = df["image"].fillna("").astype(str)
    return df


def _fits(v: object) -> bool:
    return str(v).strip().lower() == "true"


def _page(ctx: FigureContext, scene: str, g: pd.DataFrame, tally: Counter[str]
          ) -> plt.Figure:
    ref = g[g["strategy"] == "reference"]
    cand = g[g["strategy"] != "reference"]
    imgs = cand[cand["image"] != ""]
    methods = list(dict.fromkeys(imgs["method"]))
    budgets = sorted(imgs["budget_mib"].unique())
    n_rows = max(2, len(methods))
    n_cols = len(budgets) + 1
    fig = plt.figure(figsize=(min(MAX_WIDTH_IN, PLOT_W + IMAGE_W * n_cols),
                              max(5.2, 1.9 * n_rows + 0.6)), layout="constrained")
    gs = fig.add_gridspec(n_rows, 1 + n_cols, width_ratios=[PLOT_W * 1.25] + [IMAGE_W] * n_cols)
    half = n_rows // 2
    axes = [fig.add_subplot(gs[:half, 0]), fig.add_subplot(gs[half:, 0])]
    for ax, col, what in zip(axes, ("shade_rmse", "depth_rmse"),
                             ("shading RMSE", "depth RMSE / scene size"), strict=True):
        for (method, strategy), s in cand.groupby(["method", "strategy"], sort=True):
            s = s.sort_values("budget_mib")
            pos = s[s[col] > 0]
            if ax is axes[0]:
                tally["with zero error (log axis)"] += len(s) - len(pos)
            marker, ls = _STRATEGY.get(str(strategy), ("^", ":"))
            color = method_color(str(method))
            x = pos["budget_mib"] * MIB
            ax.plot(x, pos[col], marker=marker, ls=ls, color=color, ms=4,
                    label=f"{method}, {'N = screen' if strategy == 'screen' else 'uniform N'}")
            over = pos[~pos["fits"].map(_fits)]
            if not over.empty:
                ax.plot(over["budget_mib"] * MIB, over[col], "x", color="k", ms=6,
                        label="measured bytes over the budget")
        finish_axes(ax, what, "memory budget", what, x_kind="bytes")
    for r, method in enumerate(methods):
        for c, budget in enumerate(budgets):
            row = imgs[(imgs["method"] == method) & (imgs["budget_mib"] == budget)]
            ax = fig.add_subplot(gs[r, 1 + c])
            if row.empty:
                ax.set_visible(False)
                continue
            rr = row.iloc[0]
            _show(ax, ctx, str(rr["image"]), f"{method} N = {rr['N']}, "
                  f"{human_bytes(budget * MIB)}\nshading RMSE {rr['shade_rmse']:.3f}", tally)
    if not ref.empty and ref.iloc[0]["image"]:
        rr = ref.iloc[0]
        _show(fig.add_subplot(gs[0, n_cols]), ctx, str(rr["image"]),
              f"reference: {rr['method']}\nN <= {int(rr['max_level'])}", tally)
    w, h = int(g["width"].iloc[0]), int(g["height"].iloc[0])
    fig.suptitle(short(f"Image error at equal memory: {scene}, {w}x{h}", 90), fontsize=10)
    return fig


def _show(ax: plt.Axes, ctx: FigureContext, rel: str, title: str, tally: Counter[str]) -> None:
    path = Path(ctx.results_dir) / rel
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=7)
    if not path.exists():
        tally["images named in the CSV but missing"] += 1
        ax.text(0.5, 0.5, "image missing", ha="center", va="center", fontsize=7,
                transform=ax.transAxes)
        return
    ax.imshow(mpimg.imread(path), cmap="gray", vmin=0, vmax=1, interpolation="nearest")


def make(ctx: FigureContext) -> list[Path]:
    """One page per scene (module docstring)."""
    df = load(ctx.results_dir)
    ctx.rows_read[NAME] = len(df)
    tally = ctx.not_drawn.setdefault(NAME, Counter())
    figs = []
    for scene, g in df.groupby("scene", sort=False):
        fig = _page(ctx, str(scene), g, tally)
        n_ref = int((g["strategy"] == "reference").sum())
        text = (f"Drawn: rows of {CSV} for {scene} ({len(g)}, of which {n_ref} the "
                "reference, shown as an image); solid: the finest uniform N whose memory model "
                "fits the budget; dashed: N = screen where it fits; methods tracing the same "
                "micro-surface at the same levels have equal errors, their lines overlap; a "
                "budget no configuration of a method fits has no point")
        extra = [f"{n} {why}" for why, n in tally.items() if n]
        if extra:
            text += "; not drawn (all scenes): " + ", ".join(extra)
        handles, labels = legend_entries(fig.axes)
        fit_legend(fig, handles, labels, textwrap.fill(text, note_width(fig)))
        figs.append(fig)
    return save_pages(figs, NAME, ctx)
