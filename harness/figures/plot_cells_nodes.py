"""Work per ray against N: the flat walk's cells (direct), the march's steps, and hier's
micro-triangle tests plus its node and sub-triangle tests, from ``results/runs.csv``.

hier's total is what its traversal paid for: stored node boxes slab-tested (``mean_nodes``),
sub-triangles tested inside leaves on the fly (``mean_subs``) and micro-triangles intersected
(``mean_cells``); its cells alone are drawn dashed. The paper suite's icosphere sweep (N = 16
to 4096) holds the rows. Rows not drawn (other methods, missing counters, per-face N) are
counted under the figure, as in every comparison plot.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pandas as pd

from .common import FigureContext, ResultsMissing, load_runs
from .layout import finish_axes, title_of
from .plots import Quiet, paged_plot, panel_groups, series, swept_levels, with_level
from .style import plt

NAME = "plot_cells_nodes_vs_n"
# The per-ray work of each method: the runs.csv counter columns summed.
WORK: dict[str, tuple[str, ...]] = {
    "direct": ("mean_cells",),
    "hier": ("mean_cells", "mean_nodes", "mean_subs"),
    "march": ("mean_steps",),
}
LABEL = {"hier": " (cells + nodes + subs)"}
HINT = "run `dispbench bench --suite paper` (its icosphere N sweep) first"


def _work(df: pd.DataFrame, tally: Counter[str]) -> pd.DataFrame:
    """Rows of the WORK methods with their total per-ray work (NaN where a counter is
    missing, counted by ``series`` as not drawn); rows of other methods, or of a WORK method
    whose counter columns runs.csv lacks, are counted here."""
    method = df["method"].astype(str)
    other = ~method.isin(WORK)
    if other.any():
        tally["of methods with no work counters here (e.g. pretess)"] += int(other.sum())
    out = []
    for m, cols in WORK.items():
        g = df[method == m]
        if g.empty:
            continue
        if any(c not in df.columns for c in cols):
            tally[f"of {m} without its counter columns"] += len(g)
            continue
        vals = g[list(cols)].apply(pd.to_numeric, errors="coerce")
        out.append(g.assign(work=vals.sum(axis=1, min_count=len(cols)),
                            cells=pd.to_numeric(g["mean_cells"], errors="coerce")
                            if "mean_cells" in g.columns else float("nan")))
    return pd.concat(out) if out else df.iloc[0:0]


def make(ctx: FigureContext) -> list[Path]:
    """Cells + nodes per ray against N, one panel per scene and ray set."""
    df = load_runs(ctx, ("method", "scene", "rayset"), NAME)
    df = _work(df, ctx.not_drawn.setdefault(NAME, Counter()))
    if df.empty:
        raise ResultsMissing(f"{NAME}: no ok rows of {', '.join(WORK)} with their counters "
                             f"in {ctx.runs_csv}; {HINT}")
    groups = panel_groups(with_level(df, ctx, NAME), ("scene_label", "rayset_label"))

    def draw(ax: plt.Axes, key: tuple[str, ...], g: pd.DataFrame) -> None:
        for m in WORK:
            gm = g[g["method"].astype(str) == m]
            series(ax, gm, "N", "work", ctx, NAME, LABEL.get(m, ""))
            if m == "hier":
                series(ax, gm, "N", "cells", Quiet(ctx), NAME, " (cells)", ls="--", marker=".")
        finish_axes(ax, title_of(key), "N", "tests per ray (mean)", x_values=swept_levels(g))

    return paged_plot(ctx, NAME, groups, draw,
                      "Work per ray against N: cells (direct), steps (march), tests (hier)",
                      ["Counters do not depend on the thread count; rows at several thread "
                       "counts share a point."], h=3.1)
