"""The comparison plots, read from ``results/runs.csv`` (docs/architecture.md, "Results").

Each plot reads results and never runs a benchmark: missing rows raise ``ResultsMissing``
naming the suite to run. Optional columns (peak_rss_bytes, micro_triangles, t_err_max,
mean_cells, mean_steps, ...) are drawn when present. The x axis "N" is knob_value where the
knob is N, else the "N" in params. No row is left out silently: every plot says under it how
many rows of runs.csv it draws and why any others are not (not ok, no level N, ...).
"""

from __future__ import annotations

import re
import textwrap
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

import matplotlib.ticker as mticker
import numpy as np
import pandas as pd

from ..tables import rayset_label
from ..units import human_bytes
from .common import (
    FigureContext,
    ResultsMissing,
    bytes_per_micro_triangle,
    level_column,
    load_runs,
)
from .style import method_style, plt, save_figure

# The scenes whose reference is the analytic sphere: icosphere's names (icosphere-s0-r1, ...).
SPHERE_SCENES = re.compile(r"^icosphere(-s\d+-r[0-9.e+-]+)?$")


def machine_ram_bytes(meminfo: str | Path = "/proc/meminfo") -> int | None:
    """MemTotal of this machine in bytes, or None where /proc/meminfo is unavailable."""
    try:
        for line in Path(meminfo).read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


# -- helpers -------------------------------------------------------------------------------
def labelled(df: pd.DataFrame) -> pd.DataFrame:
    """Panel keys: the scene with its parameters, the ray set with its parameters (so that
    96x96 and 320x240 primary rays never share a line), and numeric threads."""
    def col(name: str) -> pd.Series:
        return df[name].fillna("").astype(str) if name in df.columns else pd.Series(
            "", index=df.index)

    scene = [s if p in ("", "{}") else f"{s} {p}"
             for s, p in zip(col("scene"), col("scene_params"), strict=True)]
    rays = [rayset_label(r, p) for r, p in zip(col("rayset"), col("rayset_params"), strict=True)]
    th = pd.to_numeric(df["threads"], errors="coerce") if "threads" in df.columns else 1
    return df.assign(scene_label=scene, rayset_label=rays, threads=th)


def with_level(df: pd.DataFrame, ctx: FigureContext, what: str) -> pd.DataFrame:
    """``labelled`` rows with a level column ``N``; rows with no single level N (per-face)
    are counted as not drawn."""
    df = labelled(df).assign(N=level_column(df))
    no_n = df["N"].isna() | ~(df["N"] > 0)
    if no_n.any():
        ctx.not_drawn.setdefault(what, Counter())["with no single level N (per-face)"] += int(
            no_n.sum())
    df = df[~no_n]
    if df.empty:
        raise ResultsMissing(f"{what}: no rows with a level N in {ctx.runs_csv}; run `make "
                             "bench` (or `dispbench bench --suite default`) first")
    return df


def panel_grid(keys: list[tuple[str, ...]], w: float = 3.8, h: float = 3.0
               ) -> tuple[plt.Figure, list[plt.Axes]]:
    """A figure with one panel per key, three to a row, room below for the legend."""
    n = len(keys)
    cols = min(3, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(w * cols, h * rows + 0.8), squeeze=False,
                             layout="constrained")
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def panel_groups(df: pd.DataFrame, by: Iterable[str]
                 ) -> list[tuple[tuple[str, ...], pd.DataFrame]]:
    """The rows split by the columns ``by`` that exist, as (key tuple, rows), sorted."""
    by = [c for c in by if c in df.columns]
    if not by:
        return [((), df)]
    return [((k,) if not isinstance(k, tuple) else k, g)
            for k, g in df.groupby(by, sort=True)]


def thread_styles(g: pd.DataFrame) -> dict[float, str]:
    """Line style per thread count of a whole plot (so that a label means one style in every
    panel): the largest solid, the others dashed, dotted."""
    ths = sorted(g["threads"].dropna().unique(), reverse=True)
    return {t: ("-", "--", ":", "-.")[min(i, 3)] for i, t in enumerate(ths)}


def series(ax: plt.Axes, g: pd.DataFrame, x: str, y: str, ctx: FigureContext, what: str,
            label: str = "", by_threads: bool = False, ls: str | None = None,
            marker: str | None = None, styles: dict[float, str] | None = None) -> None:
    """One line per method (and per thread count if ``by_threads``); rows sharing an x are
    merged as their median (counted); non-positive values cannot sit on a log axis (counted)."""
    keys = ["method", "threads"] if by_threads and "threads" in g.columns else ["method"]
    styles = (styles or thread_styles(g)) if by_threads else {}
    tally = ctx.not_drawn.setdefault(what, Counter())
    for k, gm in g.groupby(keys, sort=True):
        m, th = (k[0], k[1]) if len(keys) == 2 else ((k[0] if isinstance(k, tuple) else k), None)
        s = gm[[x, y]].apply(pd.to_numeric, errors="coerce")
        bad = ~((s[x] > 0) & (s[y] > 0))
        if bad.any():
            tally[f"with a non-positive or missing {y} (log axis)"] += int(bad.sum())
        s = s[~bad]
        if s.empty:
            continue
        dup = int(len(s) - s[x].nunique())
        if dup:
            ctx.merged[what] = ctx.merged.get(what, 0) + dup
        s = s.groupby(x)[y].median().sort_index()
        st = method_style(str(m))
        if marker is not None:
            st = {**st, "marker": marker, "ms": 3.0 if marker == "." else st["ms"]}
        line_ls = ls or (styles.get(th, "-") if th is not None else "-")
        name = f"{m}{label}" + (f", {th:g} thread{'s' if th != 1 else ''}" if th is not None
                                else "")
        ax.plot(s.index, s.values, ls=line_ls, label=name, **st)


def _nice_log_ticks(ax: plt.Axes, axis: str, values: np.ndarray | None = None) -> None:
    """Readable ticks on a log axis: at the given values (thinned so that labels never
    touch) or, for a range under a decade, a few plain numbers; never 1.045x10^1 labels."""
    a = ax.xaxis if axis == "x" else ax.yaxis
    lo, hi = ax.get_xlim() if axis == "x" else ax.get_ylim()
    if values is not None and len(values):
        v = np.unique(values[values > 0])
        span = max(np.log10(v.max() / v.min()), 1e-9) if len(v) > 1 else 1.0
        kept = [v[0]]
        for x in v[1:]:
            if np.log10(x / kept[-1]) >= span / 6:
                kept.append(x)
        a.set_major_locator(mticker.FixedLocator(kept))
    elif hi / lo < 10:
        ticks = [t for t in mticker.MaxNLocator(nbins=4).tick_values(lo, hi) if lo <= t <= hi
                 and t > 0]
        a.set_major_locator(mticker.FixedLocator(ticks))
    elif hi / lo < 1000:
        a.set_major_locator(mticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    else:
        a.set_major_locator(mticker.LogLocator(base=10, numticks=8))
        a.set_major_formatter(mticker.LogFormatterSciNotation())
        a.set_minor_formatter(mticker.NullFormatter())
        return
    a.set_major_formatter(mticker.FuncFormatter(lambda t, _: f"{t:.3g}"))
    a.set_minor_locator(mticker.NullLocator())


def finish_axes(ax: plt.Axes, title: str, xlabel: str, ylabel: str, logx: bool = True,
            logy: bool = True, x_values: np.ndarray | None = None) -> None:
    """Log scales, titles, and readable ticks (x at the swept values when given)."""
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if logx:
        _nice_log_ticks(ax, "x", x_values)
    if logy:
        _nice_log_ticks(ax, "y")


def swept_levels(g: pd.DataFrame) -> np.ndarray:
    """The N values of the rows (for x ticks at the swept levels)."""
    return pd.to_numeric(g["N"], errors="coerce").dropna().to_numpy()


def _legend(fig: plt.Figure, axes: list[plt.Axes], note: str = "") -> None:
    """One legend for all panels, below them, so that no panel's data is covered; ``note``
    (the row count and caveats) heads it, so the two never overlap."""
    seen: dict[str, object] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    if seen:
        leg = fig.legend(list(seen.values()), list(seen), loc="outside lower center",
                         ncol=min(4, len(seen)), frameon=False, title=note or None,
                         title_fontsize=7.5)
        if note:
            leg.get_title().set_color("0.25")
    elif note:
        fig.text(0.5, 0, note, ha="center", va="top", fontsize=7.5, color="0.25")


def footnote(fig: plt.Figure, axes: list[plt.Axes], ctx: FigureContext, what: str,
              *extra: str) -> None:
    """The legend, headed by how many rows of runs.csv are drawn and why any others are not."""
    read = ctx.rows_read.get(what, 0)
    dropped = ctx.not_drawn.get(what, Counter())
    n_out = sum(dropped.values())
    text = f"Drawn: {read - n_out} of {read} rows of {ctx.runs_csv.name}"
    if n_out:
        text += "; not drawn: " + ", ".join(f"{k} {why}" for why, k in sorted(dropped.items()))
    text += "."
    if ctx.merged.get(what):
        text += (f" {ctx.merged[what]} rows share a point with another row (same N, other "
                 "ray sets or thread counts) and are drawn as the median.")
    lines = [text, *extra]
    width = int(fig.get_figwidth() * 17)
    _legend(fig, axes, "\n".join(textwrap.fill(t, width) for t in lines))
    ctx.notes.append(f"{what}: {' '.join(lines)}")


def title_of(key: tuple[str, ...]) -> str:
    """A panel title from its key: the parts joined by slashes."""
    return " / ".join(str(k) for k in key)


# -- the plots -------------------------------------------------------------------------------
def plot_speed_vs_n(ctx: FigureContext) -> list[Path]:
    """Trace speed (Mrays/s) against N per method and thread count, log-log, one panel per
    scene and ray set."""
    what = "plot_speed_vs_n"
    df = load_runs(ctx, ("method", "scene", "rayset", "mrays_per_s"), what)
    df = with_level(df, ctx, what)
    groups = panel_groups(df, ("scene_label", "rayset_label"))
    fig, axes = panel_grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        series(ax, g, "N", "mrays_per_s", ctx, what, by_threads=True,
                styles=thread_styles(df))
        finish_axes(ax, title_of(key), "N", "Mrays/s", x_values=swept_levels(g))
    fig.suptitle("Trace speed against N (median of the repeats)")
    footnote(fig, axes, ctx, what)
    return save_figure(fig, what, ctx)


def plot_memory_vs_n(ctx: FigureContext) -> list[Path]:
    """Memory against N per method, with the machine's RAM as a horizontal line; peak RSS
    above the worker's resident set before prepare (interpreter, scene and rays)."""
    what = "plot_memory_vs_n"
    df = with_level(load_runs(ctx, ("method", "scene", "memory_bytes"), what), ctx, what)
    groups = panel_groups(df, ("scene_label",))
    ram = machine_ram_bytes()
    fig, axes = panel_grid([k for k, _ in groups])
    extra = []
    flat = 0
    for ax, (key, g) in zip(axes, groups, strict=True):
        series(ax, g, "N", "memory_bytes", ctx, what, " (reported)")
        if {"peak_rss_bytes", "rss_before_prepare_bytes"} <= set(g.columns):
            grown = (pd.to_numeric(g["peak_rss_bytes"], errors="coerce")
                     - pd.to_numeric(g["rss_before_prepare_bytes"], errors="coerce"))
            flat += int((grown <= 0).sum())
            series(ax, g.assign(rss_growth=grown), "N", "rss_growth", Quiet(ctx), what,
                    " (peak RSS above baseline)", ls=":", marker=".")
            extra = ["Peak RSS above baseline = the worker's peak resident set minus its peak "
                     "before prepare (interpreter, libraries, scene and rays), median over "
                     f"runs; {flat} runs grew by nothing (the build fitted in memory the "
                     "worker had already touched) and have no point on the log axis."]
        elif "peak_rss_bytes" in g.columns:
            series(ax, g, "N", "peak_rss_bytes", Quiet(ctx), what, " (peak RSS, whole "
                    "process)", ls=":", marker=".")
        if "micro_triangles" in g.columns:
            s = g.groupby("N")["micro_triangles"].max().sort_index()
            bpt, _ = bytes_per_micro_triangle(ctx)
            ax.plot(s.index, s.values * bpt, ls="--", color="0.5", lw=1.0,
                    label=f"stored micro-triangles x {bpt:.0f} B")
        if ram:
            ax.axhline(ram, color="k", lw=1.2, ls="-.", label=f"RAM {human_bytes(ram)}")
        finish_axes(ax, title_of(key), "N", "bytes", x_values=swept_levels(g))
    fig.suptitle("Memory against N")
    footnote(fig, axes, ctx, what, *extra)
    return save_figure(fig, what, ctx)


class Quiet:
    """A context stand-in that counts nothing: for a second series drawn from rows the
    first one already accounted for."""

    def __init__(self, ctx: FigureContext) -> None:
        self.not_drawn: dict[str, Counter[str]] = {}
        self.merged: dict[str, int] = {}
        self.runs_csv = ctx.runs_csv


def plot_build_vs_n(ctx: FigureContext) -> list[Path]:
    """Build (prepare) time against N per method and thread count."""
    what = "plot_build_vs_n"
    df = with_level(load_runs(ctx, ("method", "scene", "build_s"), what), ctx, what)
    groups = panel_groups(df, ("scene_label",))
    fig, axes = panel_grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        series(ax, g, "N", "build_s", ctx, what, by_threads=True, styles=thread_styles(df))
        finish_axes(ax, title_of(key), "N", "build seconds", x_values=swept_levels(g))
    fig.suptitle("Build time against N (median over ray sets)")
    footnote(fig, axes, ctx, what)
    return save_figure(fig, what, ctx)


def _sphere_rows(df: pd.DataFrame, ctx: FigureContext, what: str) -> pd.DataFrame:
    sph = df[df["scene"].astype(str).str.match(SPHERE_SCENES)]
    if sph.empty:
        raise ResultsMissing(f"{what}: no rows of the sphere scene (icosphere) in "
                             f"{ctx.runs_csv}; run `make bench` (or `dispbench bench --suite "
                             "default`) first")
    other = len(df) - len(sph)
    if other:
        ctx.not_drawn.setdefault(what, Counter())["of scenes without the analytic sphere"] += (
            other)
    return sph


def plot_error_vs_n(ctx: FigureContext) -> list[Path]:
    """t error against the analytic sphere vs N, with an O(1/N^2) slope line."""
    what = "plot_error_vs_n"
    df = load_runs(ctx, ("method", "scene", "rayset", "t_err_p99"), what)
    df = with_level(_sphere_rows(df, ctx, what), ctx, what)
    groups = panel_groups(df, ("scene_label", "rayset_label"))
    fig, axes = panel_grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        series(ax, g, "N", "t_err_p99", ctx, what, " p99")
        if "t_err_max" in g.columns:
            series(ax, g, "N", "t_err_max", Quiet(ctx), what, " max", ls=":", marker=".")
        ref = g[["N", "t_err_p99"]].apply(pd.to_numeric, errors="coerce").dropna()
        ref = ref[ref["t_err_p99"] > 0]
        if not ref.empty:
            n0 = ref["N"].min()
            e0 = ref.loc[ref["N"] == n0, "t_err_p99"].median()
            ns = np.geomspace(n0, ref["N"].max() if ref["N"].max() > n0 else n0 * 10, 20)
            ax.plot(ns, e0 * (n0 / ns) ** 2, color="0.4", ls="--", lw=1.0,
                    label="O(1/N²) slope")
        finish_axes(ax, title_of(key), "N", "t error / scene size", x_values=swept_levels(g))
    fig.suptitle("Error against the analytic sphere")
    footnote(fig, axes, ctx, what, "direct and pretess intersect the level-N micro-surface (the "
              "same one, so their lines coincide); march finds the continuous surface, here "
              "the sphere itself, so its error is its root finding's alone.")
    return save_figure(fig, what, ctx)


def plot_error_vs_memory(ctx: FigureContext) -> list[Path]:
    """Error at equal memory: t error p99 against memory bytes, per method and scene."""
    what = "plot_error_vs_memory"
    df = labelled(load_runs(ctx, ("method", "scene", "memory_bytes", "t_err_p99"), what))
    df = df.assign(N=level_column(df))
    groups = panel_groups(df, ("scene_label", "rayset_label"))
    fig, axes = panel_grid([k for k, _ in groups])
    tally = ctx.not_drawn.setdefault(what, Counter())
    for ax, (key, g) in zip(axes, groups, strict=True):
        # One point per (method, N): direct's memory does not change with N, so points are
        # joined in the order of N, not of memory.
        for m, gm in g.groupby("method", sort=True):
            s = gm.assign(**{c: pd.to_numeric(gm[c], errors="coerce")
                             for c in ("memory_bytes", "t_err_p99")})
            ok = (s["memory_bytes"] > 0) & (s["t_err_p99"] > 0)
            if (~ok).any():
                tally["with a non-positive error or memory (log axes)"] += int((~ok).sum())
            s = s[ok].fillna({"N": -1.0})
            dup = int(len(s) - s["N"].nunique())
            if dup:
                ctx.merged[what] = ctx.merged.get(what, 0) + dup
            s = s.groupby("N")[["memory_bytes", "t_err_p99"]].median().sort_index()
            if len(s):
                ax.plot(s["memory_bytes"], s["t_err_p99"], label=str(m),
                        **method_style(str(m)))
        refs = sorted(set(g["reference"].dropna().astype(str))) if "reference" in g else []
        ref = ", ".join(refs) or "the scene's reference"
        finish_axes(ax, f"{title_of(key)}\nagainst {ref}", "memory bytes",
                "t error p99 / scene size")
    fig.suptitle("Error at equal memory")
    footnote(fig, axes, ctx, what, "Each panel's reference is named under its title. direct and "
              "pretess intersect the level-N micro-surface; march finds the continuous (limit) "
              "surface. Against the analytic sphere march's error is its root finding's alone; "
              "against a micro-surface reference it includes the gap between the two surfaces."
              " direct (wide, pale) and march hold the same memory, so their points share x.")
    return save_figure(fig, what, ctx)


def pareto_front(memory: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points (less memory and more speed), by memory."""
    order = np.lexsort((-speed, memory))
    keep, best = [], -np.inf
    for i in order:
        if speed[i] > best:
            keep.append(i)
            best = speed[i]
    return np.array(keep, dtype=int)


def plot_speed_vs_memory(ctx: FigureContext) -> list[Path]:
    """Speed against memory, every configuration a point, with the Pareto front per thread
    count."""
    what = "plot_speed_vs_memory"
    df = labelled(load_runs(ctx, ("method", "scene", "rayset", "memory_bytes", "mrays_per_s"),
                             what))
    groups = panel_groups(df, ("scene_label", "rayset_label"))
    fig, axes = panel_grid([k for k, _ in groups])
    tally = ctx.not_drawn.setdefault(what, Counter())
    for ax, (key, g) in zip(axes, groups, strict=True):
        s = g.assign(memory_bytes=pd.to_numeric(g["memory_bytes"], errors="coerce"),
                     mrays_per_s=pd.to_numeric(g["mrays_per_s"], errors="coerce"))
        ok = (s["memory_bytes"] > 0) & (s["mrays_per_s"] > 0)
        if (~ok).any():
            tally["with non-positive memory or speed (log axes)"] += int((~ok).sum())
        s = s[ok]
        styles = thread_styles(df)
        for (m, th), gm in s.groupby(["method", "threads"], sort=True):
            st = method_style(str(m))
            filled = styles.get(th) == "-"
            ax.scatter(gm["memory_bytes"], gm["mrays_per_s"], color=st["color"],
                       marker=st["marker"], s=24 if m != "direct" else 48,
                       facecolors=st["color"] if filled else "none",
                       label=f"{m}, {th:g} thread{'s' if th != 1 else ''}", zorder=3)
        for th, gt in s.groupby("threads", sort=True):
            idx = pareto_front(gt["memory_bytes"].to_numpy(), gt["mrays_per_s"].to_numpy())
            front = gt.iloc[idx]
            ax.step(front["memory_bytes"], front["mrays_per_s"], where="post", color="k",
                    lw=0.9, ls=styles.get(th, "-"), zorder=2,
                    label=f"Pareto front, {th:g} thread{'s' if th != 1 else ''}")
        finish_axes(ax, title_of(key), "memory bytes", "Mrays/s")
    fig.suptitle("Speed against memory")
    footnote(fig, axes, ctx, what, "Filled marks and solid fronts: the largest thread count; "
              "hollow marks and dashed fronts: fewer threads.")
    return save_figure(fig, what, ctx)


def plot_cells_vs_n(ctx: FigureContext) -> list[Path]:
    """Mean cells (direct) or steps (march) per ray against N."""
    what = "plot_cells_vs_n"
    df = load_runs(ctx, ("method", "scene", "rayset"), what)
    cols = [c for c in ("mean_cells", "mean_steps") if c in df.columns]
    if not cols:
        raise ResultsMissing(f"{what}: {ctx.runs_csv} has no mean_cells or mean_steps "
                             "column; run `make bench` (or `dispbench bench --suite default`)")
    has = df[cols].apply(pd.to_numeric, errors="coerce").gt(0).any(axis=1)
    if (~has).any():
        ctx.not_drawn.setdefault(what, Counter())[
            "without a cell or step counter (e.g. pretess), or with none counted"] += int(
            (~has).sum())
    df = df[has]
    if df.empty:
        raise ResultsMissing(f"{what}: no ok rows with cells or steps per ray in "
                             f"{ctx.runs_csv}; run `make bench` first")
    df = with_level(df, ctx, what)
    groups = panel_groups(df, ("scene_label", "rayset_label"))
    fig, axes = panel_grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        for c, ls in zip(cols, ("-", "--"), strict=False):
            present = g[pd.to_numeric(g[c], errors="coerce") > 0]
            series(ax, present, "N", c, Quiet(ctx), what, f" ({c.split('_')[1]})", ls=ls)
        finish_axes(ax, title_of(key), "N", "per ray (mean)", x_values=swept_levels(g))
    fig.suptitle("Cells or steps per ray against N")
    footnote(fig, axes, ctx, what, "Counters do not depend on the thread count; rows at several "
              "thread counts share a point.")
    return save_figure(fig, what, ctx)


PLOTS = {
    "plot_speed_vs_n": plot_speed_vs_n,
    "plot_memory_vs_n": plot_memory_vs_n,
    "plot_build_vs_n": plot_build_vs_n,
    "plot_error_vs_n": plot_error_vs_n,
    "plot_error_vs_memory": plot_error_vs_memory,
    "plot_speed_vs_memory": plot_speed_vs_memory,
    "plot_cells_vs_n": plot_cells_vs_n,
}
