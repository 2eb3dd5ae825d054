"""plot_cache: the geometry cache's speed against its budget, one line per ray order (and per
start: a cold cache per trace, or kept across traces), with direct, pretess and march on the
same rays as horizontal references, and 0.91 x the warm unlimited cache (kept, 100 %,
tiles; Benthin et al. 2015's mark for a small cache); one panel per scene, N, ray set and
thread count (from results/runs.csv, rows of the `cache` suite or the default suite's
slice). Rows not drawn are counted under the figure by reason."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pandas as pd

from ..tables_cache import cache_frame, subject
from .common import OTHER_SET, FigureContext, ResultsMissing, experiment_frame
from .layout import finish_axes, title_of
from .plots import ERROR_BAR_NOTE, error_bars, paged_plot, speed_range
from .style import method_color, plt

NAME = "plot_cache"
_ORDER_STYLE = {"tiles": "-", "given": "-.", "shuffled": "--"}


def _drop(ok: pd.DataFrame, bad: pd.Series, why: str, tally: Counter[str]) -> pd.DataFrame:
    if bad.any():
        tally[why] += int(bad.sum())
    return ok[~bad]


def make(ctx: FigureContext) -> list[Path]:
    """Mrays/s against budget (fraction of the whole tessellation's bytes), log-log, one
    panel per scene, N, ray set and thread count; every row of runs.csv not drawn is counted
    under the figure by reason."""
    if not ctx.runs_csv.exists():
        raise ResultsMissing(f"{NAME}: {ctx.runs_csv} not found; run `dispbench bench "
                             "--suite cache` (or `make bench`) first")
    sub = subject()
    if sub is None:
        raise ResultsMissing(f"{NAME}: no registered method declares references (Method)")
    cm = sub[0]
    frame, total = experiment_frame(ctx.results_dir, NAME)
    ok = cache_frame(frame)
    if not ok.empty:
        ok = ok[(ok["method"] != cm) | (ok["budget_key"] <= 1.0)]
    if ok.empty or not (ok["method"] == cm).any():
        raise ResultsMissing(f"{NAME}: no ok `{cm}` rows with budget_fraction in "
                             f"{ctx.runs_csv}; run `dispbench bench --suite {cm}` first")
    ctx.rows_read[NAME] = total
    tally = ctx.not_drawn.setdefault(NAME, Counter())
    if total > len(frame):
        tally[OTHER_SET] += total - len(frame)
    bad = frame["status"].astype(str) != "ok"
    tally.update(frame.loc[bad, "status"].astype(str))
    other = int((~bad).sum()) - len(cache_frame(frame))
    if other:
        tally[f"of methods other than {cm} and its references"] += other
    big = int((cache_frame(frame)["method"] == cm).sum() - (ok["method"] == cm).sum())
    if big:
        tally[f"of {cm} budgets above 100 % or in MB"] += big
    ok = _drop(ok, ~(ok["mrays"] > 0), "with no positive Mrays/s (log axis)", tally)
    ok = ok.assign(threads=pd.to_numeric(ok["threads"], errors="coerce"))
    panel = ["scene_label", "N", "rays", "threads"]
    keys = sorted({k for k, g in ok.groupby(panel) if (g["method"] == cm).any()})
    drawn = set(keys)
    in_panel = pd.Series([k in drawn for k in zip(*(ok[c] for c in panel), strict=True)],
                         index=ok.index, dtype=bool)
    ok = _drop(ok, ~in_panel, f"references with no {cm} run on the same scene, N, rays and "
               "threads", tally)
    ok = speed_range(ok)

    def draw(ax: plt.Axes, key: tuple[object, ...], _: object) -> None:
        g = ok[(ok["scene_label"] == key[0]) & (ok["N"] == key[1]) & (ok["rays"] == key[2])
               & (ok["threads"] == key[3])]
        c = g[g["method"] == cm]
        for (start, order), go in c.groupby(["start", "order"], sort=True):
            s = go.groupby("budget_key")["mrays"].median().sort_index()
            ctx.merged[NAME] = ctx.merged.get(NAME, 0) + len(go) - len(s)
            ax.plot(100 * s.index, s.values, ls=_ORDER_STYLE.get(order, ":"),
                    marker="o" if start == "cold" else "s", mfc="none" if start == "kept" else None,
                    color=method_color(cm), label=f"{cm} {start}, {order}")
            error_bars(ax, 100 * s.index, go.groupby("budget_key")["mrays_lo"].min()
                       .reindex(s.index), go.groupby("budget_key")["mrays_hi"].max()
                       .reindex(s.index), method_color(cm))
        warm = c[(c["start"] == "kept") & (c["budget_key"] == 1.0) & (c["order"] == "tiles")]
        if not warm.empty:
            # Benthin et al. 2015: a small cache reached at least 91 % of the unlimited one.
            ax.axhline(0.91 * warm["mrays"].median(), color="0.5", lw=0.8, ls=":",
                       label="0.91 x warm 100 %, tiles (Benthin 2015)")
        orders = set(c["order"])
        refs = g[g["method"] != cm]
        off = ~refs["order"].isin(orders)
        if off.any():
            tally[f"references in a ray order no {cm} run of their panel used"] += int(
                off.sum())
        for (m, order), gr in refs[~off].groupby(["method", "order"], sort=True):
            ctx.merged[NAME] = ctx.merged.get(NAME, 0) + len(gr) - 1
            ax.axhline(gr["mrays"].median(), color=method_color(str(m)), lw=1,
                       ls=_ORDER_STYLE.get(order, ":"), label=f"{m}, {order}")
        th = f"{key[3]:g} thread{'s' if key[3] != 1 else ''}"
        finish_axes(ax, title_of((key[0], f"N = {key[1]:g}, {key[2]}, {th}")),
                    "budget (% of the whole tessellation)", "Mrays/s")

    return paged_plot(ctx, NAME, [(k, None) for k in keys], draw,
                      "Geometry cache: speed against budget",
                      ["Horizontal lines: the reference methods on the same rays; dotted "
                       "grey: 0.91 x the warm unlimited cache. " + ERROR_BAR_NOTE], h=3.1)
