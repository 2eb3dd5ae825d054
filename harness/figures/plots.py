"""The comparison plots, read from ``results/runs.csv`` (docs/architecture.md, "Results").

Each plot reads results and never runs a benchmark: missing rows raise ``ResultsMissing``
naming the suite to run. Optional columns (peak_rss_bytes, micro_triangles, t_err_max,
mean_cells, mean_steps, ...) are drawn when present. The x axis "N" is knob_value where the
knob is N, else the "N" in params. No row is left out silently: every plot says under it how
many rows of runs.csv it draws and why any others are not (not ok, no level N, ...).

Rows are grouped by experiment: a panel is one ``scene_label`` (the scene with its
parameters) and, where the quantity depends on the rays, one ``rayset_label``, both as
``tables.load_frame`` makes them, never the scene's registry name alone. A plot with more
than ``layout.MAX_PANELS`` panels is split into pages (``<name>.png``, ``<name>_p2.png``).
"""

from __future__ import annotations

import re
import textwrap
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..units import human_bytes
from .common import (
    FigureContext,
    ResultsMissing,
    bytes_per_micro_triangle,
    level_column,
    load_runs,
    method_variant,
)
from .layout import (
    finish_axes,
    fit_legend,
    legend_entries,
    note_width,
    paginate,
    panel_grid,
    save_pages,
    thread_key_lines,
    title_of,
)
from .style import method_style, plt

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
    """The rows with numeric threads and the experiment labels of ``tables.load_frame``
    (``scene_label``, ``rayset_label``), which every panel is keyed by."""
    missing = [c for c in ("scene_label", "rayset_label") if c not in df.columns]
    if missing:
        raise ValueError(f"rows have no {', '.join(missing)}: load them with "
                         "figures.common.load_runs (tables.load_frame)")
    th = pd.to_numeric(df["threads"], errors="coerce") if "threads" in df.columns else 1
    col = {c: (df[c] if c in df.columns else pd.Series("", index=df.index))
           for c in ("knob", "params")}
    variant = [method_variant(m, k, p) for m, k, p in
               zip(df["method"], col["knob"], col["params"], strict=True)]
    return df.assign(threads=th, variant=variant)


def variant_style(variant: str, method: str) -> dict[str, Any]:
    """A line's style: its method's; a variant of it (other parameters) keeps the method's
    colour and takes a marker of its own, derived from its name."""
    st = method_style(method)
    if variant == method:
        return st
    return {**st, "marker": method_style(variant)["marker"]}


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


def panel_groups(df: pd.DataFrame, by: Iterable[str]
                 ) -> list[tuple[tuple[str, ...], pd.DataFrame]]:
    """The rows split by the columns ``by`` that exist, as (key tuple, rows), sorted."""
    by = [c for c in by if c in df.columns]
    if not by:
        return [((), df)]
    return [((k,) if not isinstance(k, tuple) else k, g)
            for k, g in df.groupby(by, sort=True)]


def thread_styles(g: pd.DataFrame) -> dict[float, str]:
    """Line style per thread count of a whole plot (so that a style means one count on every
    panel and page): the largest solid, the others dashed, dotted."""
    ths = sorted(g["threads"].dropna().unique(), reverse=True)
    return {t: ("-", "--", ":", "-.")[min(i, 3)] for i, t in enumerate(ths)}


def speed_range(df: pd.DataFrame) -> pd.DataFrame:
    """``mrays_lo`` and ``mrays_hi``: Mrays/s of the slowest and the fastest timed repeat
    (n_rays over trace_s_max and trace_s_min), NaN where runs.csv does not hold them."""
    nan = pd.Series(np.nan, index=df.index)
    n = pd.to_numeric(df.get("n_rays", nan), errors="coerce")
    t_max = pd.to_numeric(df.get("trace_s_max", nan), errors="coerce")
    t_min = pd.to_numeric(df.get("trace_s_min", nan), errors="coerce")
    return df.assign(mrays_lo=n / t_max.where(t_max > 0) / 1e6,
                     mrays_hi=n / t_min.where(t_min > 0) / 1e6)


def error_bars(ax: plt.Axes, x: Any, lo: Any, hi: Any, color: Any, zorder: float = 2.5
               ) -> None:
    """Vertical bars from ``lo`` to ``hi`` at ``x`` (where both are known), with caps."""
    x, lo, hi = (np.asarray(v, dtype=float) for v in (x, lo, hi))
    ok = np.isfinite(lo) & np.isfinite(hi) & (lo > 0) & (hi >= lo)
    if ok.any():
        ax.errorbar(x[ok], (lo[ok] * hi[ok]) ** 0.5,
                    yerr=[(lo[ok] * hi[ok]) ** 0.5 - lo[ok], hi[ok] - (lo[ok] * hi[ok]) ** 0.5],
                    fmt="none", ecolor=color, elinewidth=0.9, capsize=2.0, zorder=zorder)


def series(ax: plt.Axes, g: pd.DataFrame, x: str, y: str, ctx: FigureContext, what: str,
           label: str = "", by_threads: bool = False, ls: str | None = None,
           marker: str | None = None, styles: dict[float, str] | None = None,
           err: tuple[str, str] | None = None) -> None:
    """One line per method variant (and per thread count if ``by_threads``); rows sharing an x are
    merged as their median (counted); non-positive values cannot sit on a log axis (counted).
    ``err`` names the columns of each row's low and high value (the repeats' range): bars
    from the lowest to the highest of the rows merged at an x."""
    line = "variant" if "variant" in g.columns else "method"
    keys = [line, "threads"] if by_threads and "threads" in g.columns else [line]
    styles = (styles or thread_styles(g)) if by_threads else {}
    tally = ctx.not_drawn.setdefault(what, Counter())
    for k, gm in g.groupby(keys, sort=True):
        m, th = (k[0], k[1]) if len(keys) == 2 else ((k[0] if isinstance(k, tuple) else k), None)
        method = str(gm["method"].iloc[0])
        cols = [x, y, *(err or ())]
        s = gm[cols].apply(pd.to_numeric, errors="coerce")
        bad = ~((s[x] > 0) & (s[y] > 0))
        if bad.any():
            tally[f"with a non-positive or missing {y} (log axis)"] += int(bad.sum())
        s = s[~bad]
        if s.empty:
            continue
        dup = int(len(s) - s[x].nunique())
        if dup:
            ctx.merged[what] = ctx.merged.get(what, 0) + dup
        med = s.groupby(x)[y].median().sort_index()
        st = variant_style(str(m), method)
        if marker is not None:
            st = {**st, "marker": marker, "ms": 3.0 if marker == "." else st["ms"]}
        line_ls = ls or (styles.get(th, "-") if th is not None else "-")
        name = f"{m}{label}" + (f", {th:g} thread{'s' if th != 1 else ''}" if th is not None
                                else "")
        ax.plot(med.index, med.values, ls=line_ls, label=name, **st)
        if err:
            lo = s.groupby(x)[err[0]].min().reindex(med.index)
            hi = s.groupby(x)[err[1]].max().reindex(med.index)
            error_bars(ax, med.index, lo, hi, st["color"])


def swept_levels(g: pd.DataFrame) -> np.ndarray:
    """The N values of the rows (for x ticks at the swept levels)."""
    return pd.to_numeric(g["N"], errors="coerce").dropna().to_numpy()


def footnote(fig: plt.Figure, axes: list[plt.Axes], ctx: FigureContext, what: str,
             *extra: str, thread_keys: Sequence[tuple[str, Any]] = (), page: str = "",
             record: bool = True) -> None:
    """The legend, headed by how many rows of runs.csv are drawn and why any others are not
    (over all pages of the plot; ``page`` says which one this is). ``record`` adds the note
    to ``ctx.notes`` (once per plot)."""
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
    if record:
        ctx.notes.append(f"{what}: {' '.join(lines)}")
    if page:
        lines[0] = f"{page[0].upper()}{page[1:]}. All pages: {lines[0]}"
    width = note_width(fig)
    handles, labels = legend_entries(axes, thread_keys)
    fit_legend(fig, handles, labels, "\n".join(textwrap.fill(t, width) for t in lines))


PanelFn = Callable[[plt.Axes, tuple[str, ...], pd.DataFrame], None]


def paged_plot(ctx: FigureContext, what: str, groups: list[tuple[tuple[str, ...], Any]],
               draw: PanelFn, title: str, extra: Callable[[], Sequence[str]] | Sequence[str] = (),
               thread_keys: Sequence[tuple[str, Any]] = (), h: float = 3.0) -> list[Path]:
    """Draw one panel per group with ``draw(ax, key, rows)``, at most ``layout.MAX_PANELS``
    to a figure (pages), each with the title, the legend and the row count under it (the
    count and ``extra`` notes, a callable when they depend on what was drawn, are written
    after every page is drawn, so that they cover the whole plot); save every page."""
    pages = paginate(groups)
    drawn = []
    for page in pages:
        fig, axes = panel_grid([k for k, _ in page], h=h)
        for ax, (key, g) in zip(axes, page, strict=True):
            draw(ax, key, g)
        drawn.append((fig, axes))
    notes = list(extra() if callable(extra) else extra)
    n = len(drawn)
    for i, (fig, axes) in enumerate(drawn):
        fig.suptitle(title + (f" ({i + 1} of {n})" if n > 1 else ""))
        footnote(fig, axes, ctx, what, *notes, thread_keys=thread_keys,
                 page=f"page {i + 1} of {n}" if n > 1 else "", record=i == 0)
    return save_pages([f for f, _ in drawn], what, ctx)


class Quiet:
    """A context stand-in that counts nothing: for a second series drawn from rows the
    first one already accounted for."""

    def __init__(self, ctx: FigureContext) -> None:
        self.not_drawn: dict[str, Counter[str]] = {}
        self.merged: dict[str, int] = {}
        self.runs_csv = ctx.runs_csv


ERROR_BAR_NOTE = ("Error bars: the slowest to the fastest timed repeat (trace_s_max, "
                  "trace_s_min), over the rows drawn at that point.")


# -- the plots -------------------------------------------------------------------------------
def plot_speed_vs_n(ctx: FigureContext) -> list[Path]:
    """Trace speed (Mrays/s) against N per method and thread count, log-log, one panel per
    scene and ray set (pages of at most six panels), with the repeats' range as error bars."""
    what = "plot_speed_vs_n"
    df = load_runs(ctx, ("method", "scene", "rayset", "mrays_per_s"), what)
    df = speed_range(with_level(df, ctx, what))
    styles = thread_styles(df)

    def draw(ax: plt.Axes, key: tuple[str, ...], g: pd.DataFrame) -> None:
        series(ax, g, "N", "mrays_per_s", ctx, what, by_threads=True, styles=styles,
               err=("mrays_lo", "mrays_hi"))
        finish_axes(ax, title_of(key), "N", "Mrays/s", x_values=swept_levels(g))

    return paged_plot(ctx, what, panel_groups(df, ("scene_label", "rayset_label")), draw,
                      "Trace speed against N (median of the repeats)", [ERROR_BAR_NOTE],
                      thread_key_lines(styles))


def plot_memory_vs_n(ctx: FigureContext) -> list[Path]:
    """Memory against N per method, with the machine's RAM as a horizontal line; peak RSS
    above the worker's resident set before prepare (interpreter, scene and rays). One panel
    per scene: memory does not depend on the rays (rows of several ray sets share a point)."""
    what = "plot_memory_vs_n"
    df = with_level(load_runs(ctx, ("method", "scene", "memory_bytes"), what), ctx, what)
    ram = machine_ram_bytes()
    rss = {"flat": 0, "growth": False}

    def draw(ax: plt.Axes, key: tuple[str, ...], g: pd.DataFrame) -> None:
        series(ax, g, "N", "memory_bytes", ctx, what, " (reported)")
        if {"peak_rss_bytes", "rss_before_prepare_bytes"} <= set(g.columns):
            grown = (pd.to_numeric(g["peak_rss_bytes"], errors="coerce")
                     - pd.to_numeric(g["rss_before_prepare_bytes"], errors="coerce"))
            rss["flat"] += int((grown <= 0).sum())
            rss["growth"] = True
            series(ax, g.assign(rss_growth=grown), "N", "rss_growth", Quiet(ctx), what,
                   " (peak RSS above baseline)", ls=":", marker=".")
        elif "peak_rss_bytes" in g.columns:
            series(ax, g, "N", "peak_rss_bytes", Quiet(ctx), what, " (peak RSS, whole "
                   "process)", ls=":", marker=".")
        if "micro_triangles" in g.columns:
            s = (g.assign(mt=pd.to_numeric(g["micro_triangles"], errors="coerce"))
                 .groupby("N")["mt"].max().dropna().sort_index())
            bpt, _ = bytes_per_micro_triangle(ctx)
            if len(s):
                ax.plot(s.index, s.values * bpt, ls="--", color="0.5", lw=1.0,
                        label=f"stored micro-triangles x {bpt:.0f} B")
        if ram:
            ax.axhline(ram, color="k", lw=1.2, ls="-.", label=f"RAM {human_bytes(ram)}")
        finish_axes(ax, title_of(key), "N", "memory (IEC units)", x_values=swept_levels(g),
                    y_kind="bytes")

    def extra() -> list[str]:
        if not rss["growth"]:
            return []
        return ["Peak RSS above baseline = the worker's peak resident set minus its peak "
                "before prepare (interpreter, libraries, scene and rays), median over "
                f"runs; {rss['flat']} runs grew by nothing (the build fitted in memory the "
                "worker had already touched) and have no point on the log axis."]

    return paged_plot(ctx, what, panel_groups(df, ("scene_label",)), draw,
                      "Memory against N", extra)


def plot_build_vs_n(ctx: FigureContext) -> list[Path]:
    """Build (prepare) time against N per method and thread count, one panel per scene (the
    build does not depend on the rays: rows of several ray sets share a point)."""
    what = "plot_build_vs_n"
    df = with_level(load_runs(ctx, ("method", "scene", "build_s"), what), ctx, what)
    styles = thread_styles(df)

    def draw(ax: plt.Axes, key: tuple[str, ...], g: pd.DataFrame) -> None:
        series(ax, g, "N", "build_s", ctx, what, by_threads=True, styles=styles)
        finish_axes(ax, title_of(key), "N", "build seconds", x_values=swept_levels(g))

    return paged_plot(ctx, what, panel_groups(df, ("scene_label",)), draw,
                      "Build time against N (median over ray sets)",
                      thread_keys=thread_key_lines(styles))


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

    def draw(ax: plt.Axes, key: tuple[str, ...], g: pd.DataFrame) -> None:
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

    return paged_plot(ctx, what, panel_groups(df, ("scene_label", "rayset_label")), draw,
                      "Error against the analytic sphere",
                      ["direct and pretess intersect the level-N micro-surface (the same one, "
                       "so their lines coincide); march finds the continuous surface, here the "
                       "sphere itself, so its error is its root finding's alone."])


def plot_error_vs_memory(ctx: FigureContext) -> list[Path]:
    """Error at equal memory: t error p99 against memory (IEC units), per method, one panel
    per scene and ray set."""
    what = "plot_error_vs_memory"
    df = labelled(load_runs(ctx, ("method", "scene", "memory_bytes", "t_err_p99"), what))
    df = df.assign(N=level_column(df))
    tally = ctx.not_drawn.setdefault(what, Counter())

    def draw(ax: plt.Axes, key: tuple[str, ...], g: pd.DataFrame) -> None:
        # One point per (method, N): direct's memory does not change with N, so points are
        # joined in the order of N, not of memory.
        for m, gm in g.groupby("variant", sort=True):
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
                        **variant_style(str(m), str(gm["method"].iloc[0])))
        refs = sorted({r for r in g["reference"].dropna().astype(str) if r}
                      ) if "reference" in g else []
        ref = ", ".join(refs) or "the scene's reference"
        finish_axes(ax, title_of((*key, f"against {ref}")), "memory (IEC units)",
                    "t error p99 / scene size", x_kind="bytes")

    return paged_plot(ctx, what, panel_groups(df, ("scene_label", "rayset_label")), draw,
                      "Error at equal memory",
                      ["Each panel's reference is named under its title. direct and pretess "
                       "intersect the level-N micro-surface; march finds the continuous "
                       "(limit) surface. Against the analytic sphere march's error is its "
                       "root finding's alone; against a micro-surface reference it includes "
                       "the gap between the two surfaces. direct (wide, pale) and march hold "
                       "the same memory, so their points share x."])


def pareto_front(memory: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points (less memory and more speed), by memory."""
    order = np.lexsort((-speed, memory))
    keep, best = [], -np.inf
    for i in order:
        if speed[i] > best:
            keep.append(i)
            best = speed[i]
    return np.array(keep, dtype=int)


def level_text(row: pd.Series) -> str:
    """A point's level for its label: N as an integer, else the knob's value (per-face)."""
    n = row.get("N")
    if isinstance(n, (int, float)) and np.isfinite(n) and n > 0:
        return f"{n:g}"
    kv = str(row.get("knob_value", "") or "")
    return kv if row.get("knob") == "N" else ""


def _beneath(variant: str, g: pd.DataFrame) -> bool:
    """Whether a method's plain variant is drawn beneath the others (its declared
    ``plot_style`` zorder below the default 3): its scatter mark is drawn larger, so that a
    mark on top of it shows inside."""
    method = str(g["method"].iloc[0])
    return variant == method and float(method_style(method).get("zorder", 3)) < 3  # type: ignore[arg-type]


def plot_speed_vs_memory(ctx: FigureContext) -> list[Path]:
    """Speed against memory, every configuration a point labelled with its N and with the
    repeats' range as an error bar, and the Pareto front per thread count."""
    what = "plot_speed_vs_memory"
    df = labelled(load_runs(ctx, ("method", "scene", "rayset", "memory_bytes", "mrays_per_s"),
                            what))
    df = speed_range(df.assign(N=level_column(df)))
    tally = ctx.not_drawn.setdefault(what, Counter())
    styles = thread_styles(df)

    def draw(ax: plt.Axes, key: tuple[str, ...], g: pd.DataFrame) -> None:
        s = g.assign(memory_bytes=pd.to_numeric(g["memory_bytes"], errors="coerce"),
                     mrays_per_s=pd.to_numeric(g["mrays_per_s"], errors="coerce"))
        ok = (s["memory_bytes"] > 0) & (s["mrays_per_s"] > 0)
        if (~ok).any():
            tally["with non-positive memory or speed (log axes)"] += int((~ok).sum())
        s = s[ok]
        for (m, th), gm in s.groupby(["variant", "threads"], sort=True):
            st = variant_style(str(m), str(gm["method"].iloc[0]))
            filled = styles.get(th) == "-"
            ax.scatter(gm["memory_bytes"], gm["mrays_per_s"], color=st["color"],
                       marker=st["marker"], s=48 if _beneath(str(m), gm) else 24,
                       facecolors=st["color"] if filled else "none",
                       label=f"{m}, {th:g} thread{'s' if th != 1 else ''}", zorder=3)
            error_bars(ax, gm["memory_bytes"], gm["mrays_lo"], gm["mrays_hi"], st["color"])
        for th, gt in s.groupby("threads", sort=True):
            idx = pareto_front(gt["memory_bytes"].to_numpy(), gt["mrays_per_s"].to_numpy())
            front = gt.iloc[idx]
            ax.step(front["memory_bytes"], front["mrays_per_s"], where="post", color="k",
                    lw=0.9, ls=styles.get(th, "-"), zorder=2,
                    label=f"Pareto front, {th:g} thread{'s' if th != 1 else ''}")
        finish_axes(ax, title_of(key), "memory (IEC units)", "Mrays/s", x_kind="bytes")
        # N beside each point, the largest thread count's first; a label that would touch
        # another text is left out when the figure is saved (layout.declutter).
        order = s.assign(_th=-s["threads"]).sort_values(["_th", "method", "N"])
        for _, r in order.iterrows():
            text = level_text(r)
            if text:
                t = ax.annotate(text, (r["memory_bytes"], r["mrays_per_s"]), xytext=(3, 2),
                                textcoords="offset points", fontsize=6,
                                color=method_style(str(r["method"]))["color"], zorder=4)
                t.set_in_layout(False)

    return paged_plot(ctx, what, panel_groups(df, ("scene_label", "rayset_label")), draw,
                      "Speed against memory",
                      ["Filled marks and solid fronts: the largest thread count; hollow marks "
                       "and dashed fronts: fewer threads. The small number beside a point is "
                       "its N (left out where it would touch another label). " + ERROR_BAR_NOTE],
                      thread_key_lines(styles, marker_fill=True))


def _example_without_work() -> str:
    """" (e.g. <method>)" naming the first registered method declaring no work counters."""
    from ...methods import registry

    none = [m for m in registry.names() if not registry.get(m).work_counters]
    return f" (e.g. {none[0]})" if none else ""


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
            f"without a cell or step counter{_example_without_work()}, or with none "
            "counted"] += int((~has).sum())
    df = df[has]
    if df.empty:
        raise ResultsMissing(f"{what}: no ok rows with cells or steps per ray in "
                             f"{ctx.runs_csv}; run `make bench` first")
    df = with_level(df, ctx, what)

    def draw(ax: plt.Axes, key: tuple[str, ...], g: pd.DataFrame) -> None:
        for c, ls in zip(cols, ("-", "--"), strict=False):
            present = g[pd.to_numeric(g[c], errors="coerce") > 0]
            series(ax, present, "N", c, Quiet(ctx), what, f" ({c.split('_')[1]})", ls=ls)
        finish_axes(ax, title_of(key), "N", "per ray (mean)", x_values=swept_levels(g))

    return paged_plot(ctx, what, panel_groups(df, ("scene_label", "rayset_label")), draw,
                      "Cells or steps per ray against N",
                      ["Counters do not depend on the thread count; rows at several thread "
                       "counts share a point."])


PLOTS = {
    "plot_speed_vs_n": plot_speed_vs_n,
    "plot_memory_vs_n": plot_memory_vs_n,
    "plot_build_vs_n": plot_build_vs_n,
    "plot_error_vs_n": plot_error_vs_n,
    "plot_error_vs_memory": plot_error_vs_memory,
    "plot_speed_vs_memory": plot_speed_vs_memory,
    "plot_cells_vs_n": plot_cells_vs_n,
}
