"""The comparison plots, read from ``results/runs.csv`` (docs/architecture.md, "Results").

Each plot reads results and never runs a benchmark: missing rows raise ``ResultsMissing``
naming the suite to run. Rows with a status other than ``ok`` are left out; optional columns
(peak_rss_bytes, micro_triangles, t_err_max, mean_cells, mean_steps, ...) are drawn
when present. The x axis "N" is knob_value where the knob is N, else the "N" in params; rows
with neither (e.g. a step-only march) are left out of the N plots and listed in a note.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from ..units import human_bytes
from .common import (
    FigureContext,
    ResultsMissing,
    bytes_per_micro_triangle,
    level_column,
    load_runs,
)
from .style import method_color, plt, save_figure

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
def _with_level(df: pd.DataFrame, ctx: FigureContext, what: str) -> pd.DataFrame:
    df = df.assign(N=level_column(df))
    skipped = sorted(set(df.loc[df["N"].isna(), "method"].astype(str)))
    if skipped:
        ctx.notes.append(f"{what}: rows of {', '.join(skipped)} have no N and are not drawn")
    df = df[df["N"].notna() & (df["N"] > 0)]
    if df.empty:
        raise ResultsMissing(f"{what}: no rows with a level N in {ctx.runs_csv}; run `make "
                             "bench` (or `dispbench bench --suite default`) first")
    return df


def _threads(df: pd.DataFrame, ctx: FigureContext, what: str) -> tuple[pd.DataFrame, str]:
    """Compare at one thread count: the largest in the file."""
    if "threads" not in df.columns:
        return df, ""
    th = pd.to_numeric(df["threads"], errors="coerce")
    top = th.max()
    if th.nunique() > 1:
        ctx.notes.append(f"{what}: drawn at threads={top:g} only")
    return df[th == top], f", threads = {top:g}"


def _grid(keys: list[tuple[str, ...]], w: float = 3.6, h: float = 3.0
          ) -> tuple[plt.Figure, list[plt.Axes]]:
    n = len(keys)
    cols = min(3, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(w * cols, h * rows + 0.8), squeeze=False,
                             layout="constrained")
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _groups(df: pd.DataFrame, by: Iterable[str]) -> list[tuple[tuple[str, ...], pd.DataFrame]]:
    by = [c for c in by if c in df.columns]
    if not by:
        return [((), df)]
    return [((k,) if not isinstance(k, tuple) else k, g)
            for k, g in df.groupby(by, sort=True)]


def _series(ax: plt.Axes, g: pd.DataFrame, x: str, y: str, label: str | None = None,
            ls: str = "-", marker: str = "o", **kw: object) -> None:
    """One line per method: median of y over duplicate x, positive values only (log axes)."""
    for m, gm in g.groupby("method", sort=True):
        s = gm[[x, y]].apply(pd.to_numeric, errors="coerce").dropna()
        s = s[(s[x] > 0) & (s[y] > 0)].groupby(x)[y].median().sort_index()
        if s.empty:
            continue
        ax.plot(s.index, s.values, ls=ls, marker=marker, color=method_color(str(m)),
                label=f"{m}{label or ''}", **kw)


def _finish(ax: plt.Axes, title: str, xlabel: str, ylabel: str, logx: bool = True,
            logy: bool = True) -> None:
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)


def _legend(fig: plt.Figure, axes: list[plt.Axes]) -> None:
    """One legend for all panels, below them, so that no panel's data is covered."""
    seen: dict[str, object] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="outside lower center",
                   ncol=min(4, len(seen)), frameon=False)


def _title(key: tuple[str, ...]) -> str:
    return " / ".join(str(k) for k in key)


# -- the plots -------------------------------------------------------------------------------
def plot_speed_vs_n(ctx: FigureContext) -> list[Path]:
    """Trace speed (Mrays/s) against N per method, log-log, one panel per scene and ray set."""
    what = "plot_speed_vs_n"
    df = load_runs(ctx, ("method", "scene", "rayset", "mrays_per_s"), what)
    df, th = _threads(_with_level(df, ctx, what), ctx, what)
    groups = _groups(df, ("scene", "rayset"))
    fig, axes = _grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        _series(ax, g, "N", "mrays_per_s")
        _finish(ax, _title(key), "N", "Mrays/s")
    _legend(fig, axes)
    fig.suptitle(f"Trace speed against N{th}")
    return save_figure(fig, what, ctx)


def plot_memory_vs_n(ctx: FigureContext) -> list[Path]:
    """Memory against N per method, with the machine's RAM as a horizontal line."""
    what = "plot_memory_vs_n"
    df = _with_level(load_runs(ctx, ("method", "scene", "memory_bytes"), what), ctx, what)
    groups = _groups(df, ("scene",))
    ram = machine_ram_bytes()
    fig, axes = _grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        _series(ax, g, "N", "memory_bytes", " (reported)")
        if "peak_rss_bytes" in g.columns:
            _series(ax, g, "N", "peak_rss_bytes", " (peak RSS)", ls=":", marker=".")
        if "micro_triangles" in g.columns:
            s = g.groupby("N")["micro_triangles"].max().sort_index()
            bpt, _ = bytes_per_micro_triangle(ctx)
            ax.plot(s.index, s.values * bpt, ls="--", color="0.5", lw=1.0,
                    label=f"stored micro-triangles x {bpt:.0f} B")
        if ram:
            ax.axhline(ram, color="k", lw=1.2, ls="-.", label=f"RAM {human_bytes(ram)}")
        _finish(ax, _title(key), "N", "bytes")
    _legend(fig, axes)
    fig.suptitle("Memory against N")
    return save_figure(fig, what, ctx)


def plot_build_vs_n(ctx: FigureContext) -> list[Path]:
    """Build (prepare) time against N per method."""
    what = "plot_build_vs_n"
    df = _with_level(load_runs(ctx, ("method", "scene", "build_s"), what), ctx, what)
    df, th = _threads(df, ctx, what)
    groups = _groups(df, ("scene",))
    fig, axes = _grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        _series(ax, g, "N", "build_s")
        _finish(ax, _title(key), "N", "build seconds")
    _legend(fig, axes)
    fig.suptitle(f"Build time against N{th}")
    return save_figure(fig, what, ctx)


def _sphere_rows(df: pd.DataFrame, ctx: FigureContext, what: str) -> pd.DataFrame:
    sph = df[df["scene"].astype(str).str.match(SPHERE_SCENES)]
    if sph.empty:
        raise ResultsMissing(f"{what}: no rows of the sphere scene (icosphere) in "
                             f"{ctx.runs_csv}; run `make bench` (or `dispbench bench --suite "
                             "default`) first")
    return sph


def plot_error_vs_n(ctx: FigureContext) -> list[Path]:
    """t error against the analytic sphere vs N, with an O(1/N^2) slope line."""
    what = "plot_error_vs_n"
    df = load_runs(ctx, ("method", "scene", "rayset", "t_err_p99"), what)
    df = _with_level(_sphere_rows(df, ctx, what), ctx, what)
    groups = _groups(df, ("scene", "rayset"))
    fig, axes = _grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        _series(ax, g, "N", "t_err_p99", " p99")
        if "t_err_max" in g.columns:
            _series(ax, g, "N", "t_err_max", " max", ls=":", marker=".")
        ref = g[["N", "t_err_p99"]].apply(pd.to_numeric, errors="coerce").dropna()
        ref = ref[ref["t_err_p99"] > 0]
        if not ref.empty:
            n0 = ref["N"].min()
            e0 = ref.loc[ref["N"] == n0, "t_err_p99"].median()
            ns = np.geomspace(n0, ref["N"].max() if ref["N"].max() > n0 else n0 * 10, 20)
            ax.plot(ns, e0 * (n0 / ns) ** 2, color="0.4", ls="--", lw=1.0,
                    label="O(1/N²) slope")
        _finish(ax, _title(key), "N", "t error / scene size")
    _legend(fig, axes)
    fig.suptitle("Error against the sphere")
    return save_figure(fig, what, ctx)


def plot_error_vs_memory(ctx: FigureContext) -> list[Path]:
    """Error at equal memory: t error p99 against memory bytes, per method and scene."""
    what = "plot_error_vs_memory"
    df = load_runs(ctx, ("method", "scene", "memory_bytes", "t_err_p99"), what)
    groups = _groups(df, ("scene", "rayset"))
    fig, axes = _grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        for m, gm in g.groupby("method", sort=True):
            s = gm[["memory_bytes", "t_err_p99"]].apply(pd.to_numeric, errors="coerce")
            s = s[(s > 0).all(axis=1)].sort_values("memory_bytes")
            ax.plot(s["memory_bytes"], s["t_err_p99"], "o-", color=method_color(str(m)),
                    label=str(m))
        _finish(ax, _title(key), "memory bytes", "t error p99 / scene size")
    _legend(fig, axes)
    fig.suptitle("Error at equal memory")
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
    """Speed against memory, every configuration a point, with the Pareto front."""
    what = "plot_speed_vs_memory"
    df = load_runs(ctx, ("method", "scene", "rayset", "memory_bytes", "mrays_per_s"), what)
    df, th = _threads(df, ctx, what)
    groups = _groups(df, ("scene", "rayset"))
    fig, axes = _grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        s = g.assign(memory_bytes=pd.to_numeric(g["memory_bytes"], errors="coerce"),
                     mrays_per_s=pd.to_numeric(g["mrays_per_s"], errors="coerce"))
        s = s[(s["memory_bytes"] > 0) & (s["mrays_per_s"] > 0)]
        for m, gm in s.groupby("method", sort=True):
            ax.scatter(gm["memory_bytes"], gm["mrays_per_s"], color=method_color(str(m)),
                       label=str(m), s=22, zorder=3)
        if not s.empty:
            idx = pareto_front(s["memory_bytes"].to_numpy(), s["mrays_per_s"].to_numpy())
            front = s.iloc[idx]
            ax.step(front["memory_bytes"], front["mrays_per_s"], where="post", color="k",
                    lw=1.0, ls="--", marker="o", mfc="none", ms=9, label="Pareto front",
                    zorder=2)
        _finish(ax, _title(key), "memory bytes", "Mrays/s")
    _legend(fig, axes)
    fig.suptitle(f"Speed against memory{th}")
    return save_figure(fig, what, ctx)


def plot_cells_vs_n(ctx: FigureContext) -> list[Path]:
    """Mean cells (direct) or steps (march) per ray against N."""
    what = "plot_cells_vs_n"
    df = load_runs(ctx, ("method", "scene", "rayset"), what)
    cols = [c for c in ("mean_cells", "mean_steps") if c in df.columns]
    if not cols:
        raise ResultsMissing(f"{what}: {ctx.runs_csv} has no mean_cells or mean_steps "
                             "column; run `make bench` (or `dispbench bench --suite default`)")
    df = df[df[cols].apply(pd.to_numeric, errors="coerce").gt(0).any(axis=1)]
    if df.empty:
        raise ResultsMissing(f"{what}: no ok rows with cells or steps per ray in "
                             f"{ctx.runs_csv}; run `make bench` first")
    df = _with_level(df, ctx, what)
    groups = _groups(df, ("scene", "rayset"))
    fig, axes = _grid([k for k, _ in groups])
    for ax, (key, g) in zip(axes, groups, strict=True):
        for c, ls in zip(cols, ("-", "--"), strict=False):
            _series(ax, g, "N", c, f" ({c.split('_')[1]})", ls=ls)
        _finish(ax, _title(key), "N", "per ray (mean)")
    _legend(fig, axes)
    fig.suptitle("Cells or steps per ray against N")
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
