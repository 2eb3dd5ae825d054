"""plot_cache: the geometry cache's speed against its budget, one line per ray order (and per
start: a cold cache per trace, or kept across traces), with
direct and pretess on the same rays as horizontal references; one panel per scene, N and
ray set (from results/runs.csv, rows of the `cache` suite or the default suite's slice)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..tables import load_frame
from ..tables_cache import cache_frame
from .common import FigureContext, ResultsMissing
from .style import method_color, plt, save_figure

NAME = "plot_cache"
_ORDER_STYLE = {"tiles": "-", "given": "-.", "shuffled": "--"}


def make(ctx: FigureContext) -> list[Path]:
    """Mrays/s against budget (fraction of the whole tessellation's bytes), log-log."""
    if not ctx.runs_csv.exists():
        raise ResultsMissing(f"{NAME}: {ctx.runs_csv} not found; run `dispbench bench "
                             "--suite cache` (or `make bench`) first")
    ok = cache_frame(load_frame(ctx.results_dir))
    if not ok.empty:
        ok = ok[(ok["method"] != "cache") | (ok["budget_key"] <= 1.0)]
    if ok.empty or not (ok["method"] == "cache").any():
        raise ResultsMissing(f"{NAME}: no ok `cache` rows with budget_fraction in "
                             f"{ctx.runs_csv}; run `dispbench bench --suite cache` first")
    th = int(pd.to_numeric(ok["threads"]).min())
    if ok["threads"].nunique() > 1:
        ctx.notes.append(f"{NAME}: drawn at threads={th} only")
    ok = ok[ok["threads"] == th]
    keys = sorted({k for k, g in ok.groupby(["scene_label", "N", "rays"])
                   if (g["method"] == "cache").any()})
    cols = min(3, len(keys))
    rows = -(-len(keys) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.8 * cols, 3.1 * rows + 0.8),
                             squeeze=False, layout="constrained")
    flat = list(axes.ravel())
    for ax in flat[len(keys):]:
        ax.set_visible(False)
    for ax, key in zip(flat, keys, strict=False):
        g = ok[(ok["scene_label"] == key[0]) & (ok["N"] == key[1]) & (ok["rays"] == key[2])]
        c = g[g["method"] == "cache"]
        for (start, order), go in c.groupby(["start", "order"], sort=True):
            s = go.groupby("budget_key")["mrays"].median().sort_index()
            ax.plot(100 * s.index, s.values, ls=_ORDER_STYLE.get(order, ":"),
                    marker="o" if start == "cold" else "s", mfc="none" if start == "kept" else None,
                    color=method_color("cache"), label=f"cache {start}, {order}")
        for m in ("direct", "pretess"):
            for order, v in g[g["method"] == m].groupby("order")["mrays"].median().items():
                if order in set(c["order"]):
                    ax.axhline(v, color=method_color(m), lw=1,
                               ls=_ORDER_STYLE.get(order, ":"), label=f"{m}, {order}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{key[0]} / N = {key[1]:g} / {key[2]}")
        ax.set_xlabel("budget (% of the whole tessellation)")
        ax.set_ylabel("Mrays/s")
    seen: dict[str, object] = {}
    for ax in flat[:len(keys)]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center",
               ncol=min(4, len(seen)), frameon=False)
    fig.suptitle(f"Geometry cache: speed against budget, threads = {th}")
    return save_figure(fig, NAME, ctx)
