"""Work per ray against N: the flat walk's cells (direct), the march's steps, and hier's
micro-triangle tests plus its node and sub-triangle tests, from ``results/runs.csv``.

hier's total is what its traversal paid for: stored node boxes slab-tested (``mean_nodes``),
sub-triangles tested inside leaves on the fly (``mean_subs``) and micro-triangles intersected
(``mean_cells``); its cells alone are drawn dashed. The paper suite's icosphere sweep (N = 16
to 4096) holds the rows.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from .common import FigureContext, ResultsMissing, level_column, load_runs
from .style import method_color, plt, save_figure

NAME = "plot_cells_nodes_vs_n"
# The per-ray work of each method: the runs.csv counter columns summed.
WORK: dict[str, tuple[str, ...]] = {
    "direct": ("mean_cells",),
    "hier": ("mean_cells", "mean_nodes", "mean_subs"),
    "march": ("mean_steps",),
}
HINT = "run `dispbench bench --suite paper` (its icosphere N sweep) first"


def _work(df: pd.DataFrame) -> pd.DataFrame:
    """Rows of the WORK methods with their total per-ray work (NaN where a column lacks)."""
    out = []
    for m, cols in WORK.items():
        g = df[df["method"].astype(str) == m]
        if g.empty or any(c not in df.columns for c in cols):
            continue
        vals = g[list(cols)].apply(pd.to_numeric, errors="coerce")
        out.append(g.assign(work=vals.sum(axis=1, min_count=len(cols)),
                            cells=pd.to_numeric(g.get("mean_cells"), errors="coerce")))
    return pd.concat(out) if out else df.iloc[0:0].assign(work=0.0, cells=0.0)


def make(ctx: FigureContext) -> list[Path]:
    """Cells + nodes per ray against N, one panel per scene and ray set."""
    df = load_runs(ctx, ("method", "scene", "rayset", "knob_value"), NAME)
    df = _work(df.assign(N=level_column(df)))
    df = df[df["N"].notna() & (df["N"] > 0) & df["work"].notna() & (df["work"] > 0)]
    if df.empty:
        raise ResultsMissing(f"{NAME}: no ok rows of {', '.join(WORK)} with their counters "
                             f"in {ctx.runs_csv}; {HINT}")
    groups = list(df.groupby(["scene", "rayset"], sort=True))
    cols = min(3, len(groups))
    rows = -(-len(groups) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.8 * cols, 3.1 * rows + 0.8), squeeze=False,
                             layout="constrained")
    flat = list(axes.ravel())
    for ax in flat[len(groups):]:
        ax.set_visible(False)
    for ax, ((scene, rayset), g) in zip(flat, groups, strict=False):
        for m, gm in g.groupby("method", sort=True):
            s = gm.groupby("N")[["work", "cells"]].median().sort_index()
            label = "hier (cells + nodes + subs)" if m == "hier" else str(m)
            ax.plot(s.index, s["work"], marker="o", color=method_color(str(m)), label=label)
            if m == "hier":
                c = s["cells"].dropna()
                ax.plot(c.index, c.values, ls="--", marker=".", color=method_color(str(m)),
                        label="hier (cells)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{scene} / {rayset}")
        ax.set_xlabel("N")
        ax.set_ylabel("tests per ray (mean)")
    seen: dict[str, object] = {}
    for ax in flat[:len(groups)]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center",
               ncol=min(4, len(seen)), frameon=False)
    fig.suptitle("Work per ray against N: cells (direct), steps (march), tests (hier)")
    return save_figure(fig, NAME, ctx)
