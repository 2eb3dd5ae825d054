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

from ..declared import work_counters
from .common import FigureContext, ResultsMissing, load_runs
from .layout import finish_axes, title_of
from .plots import Quiet, paged_plot, panel_groups, series, swept_levels, with_level
from .style import plt

NAME = "plot_cells_nodes_vs_n"
HINT = "run `dispbench bench --suite paper` (its icosphere N sweep) first"


def work_columns() -> dict[str, tuple[str, ...]]:
    """Method -> the runs.csv columns (``mean_<counter>``) summed as its per-ray work, for
    every method declaring ``work_counters``, by name."""
    return {m: tuple(f"mean_{c}" for c in cs) for m, cs in work_counters().items()}


def _label(cols: tuple[str, ...]) -> str:
    """A series' label suffix: the summed counters, where there are several."""
    return f" ({' + '.join(c[len('mean_'):] for c in cols)})" if len(cols) > 1 else ""


def _title(work: dict[str, tuple[str, ...]]) -> str:
    """The figure's title: each method's work in registry order, "tests" for a sum."""
    from ...methods import registry

    what = [f"{work[m][0][len('mean_'):] if len(work[m]) == 1 else 'tests'} ({m})"
            for m in registry.names() if m in work]
    return "Work per ray against N: " + ", ".join(what)


def _work(df: pd.DataFrame, tally: Counter[str]) -> pd.DataFrame:
    """Rows of the methods declaring work counters with their total per-ray work (NaN where
    a counter is missing, counted by ``series`` as not drawn); rows of other methods, or of a
    method whose counter columns runs.csv lacks, are counted here."""
    from ...methods import registry

    work = work_columns()
    method = df["method"].astype(str)
    other = ~method.isin(work)
    if other.any():
        none = [m for m in registry.names() if m not in work]
        eg = f" (e.g. {none[0]})" if none else ""
        tally[f"of methods with no work counters here{eg}"] += int(other.sum())
    out = []
    for m, cols in work.items():
        g = df[method == m]
        if g.empty:
            continue
        if any(c not in df.columns for c in cols):
            tally[f"of {m} without its counter columns"] += len(g)
            continue
        vals = g[list(cols)].apply(pd.to_numeric, errors="coerce")
        out.append(g.assign(work=vals.sum(axis=1, min_count=len(cols)),
                            first=pd.to_numeric(g[cols[0]], errors="coerce")))
    return pd.concat(out) if out else df.iloc[0:0]


def make(ctx: FigureContext) -> list[Path]:
    """Cells + nodes per ray against N, one panel per scene and ray set."""
    df = load_runs(ctx, ("method", "scene", "rayset"), NAME)
    work = work_columns()
    df = _work(df, ctx.not_drawn.setdefault(NAME, Counter()))
    if df.empty:
        raise ResultsMissing(f"{NAME}: no ok rows of {', '.join(work)} with their counters "
                             f"in {ctx.runs_csv}; {HINT}")
    groups = panel_groups(with_level(df, ctx, NAME), ("scene_label", "rayset_label"))

    def draw(ax: plt.Axes, key: tuple[str, ...], g: pd.DataFrame) -> None:
        for m, cols in work.items():
            gm = g[g["method"].astype(str) == m]
            series(ax, gm, "N", "work", ctx, NAME, _label(cols))
            if len(cols) > 1:
                series(ax, gm, "N", "first", Quiet(ctx), NAME, f" ({cols[0][len('mean_'):]})",
                       ls="--", marker=".")
        finish_axes(ax, title_of(key), "N", "tests per ray (mean)", x_values=swept_levels(g))

    return paged_plot(ctx, NAME, groups, draw, _title(work),
                      ["Counters do not depend on the thread count; rows at several thread "
                       "counts share a point."], h=3.1)
