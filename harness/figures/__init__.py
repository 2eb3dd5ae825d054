"""The paper's figures and the comparison plots: one module per figure, named after it.

``FIGURES`` maps a figure's name (its output file stem) to a function ``make(ctx)`` that
writes ``<ctx.out_dir>/<name>.png`` and ``.pdf``. Figures read results (``runs.csv``) and
render images (cached, ``harness/render.py``); they never run a benchmark sweep.
"""

from __future__ import annotations

import csv
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from . import (
    fig01_bumpy,
    fig02_cells2d,
    fig03_displacement1d,
    fig04_sphere_levels,
    fig05_shell3d,
    fig06_cell_indexing,
    fig07_exit_test,
    fig08_smooth_levels,
    fig09_pottery,
    fig10_terrain,
    plot_cache,
    plot_cells_nodes,
    plot_edit,
    plot_equal_memory,
)
from .common import FigureContext, FigureUnavailable, ResultsMissing
from .plots import PLOTS
from .style import apply_style

FigureFn = Callable[[FigureContext], list[Path]]

FIGURES: dict[str, FigureFn] = {
    m.NAME: m.make
    for m in (fig01_bumpy, fig02_cells2d, fig03_displacement1d, fig04_sphere_levels,
              fig05_shell3d, fig06_cell_indexing, fig07_exit_test, fig08_smooth_levels,
              fig09_pottery, fig10_terrain, plot_cache)
} | PLOTS | {plot_cells_nodes.NAME: plot_cells_nodes.make, plot_edit.NAME: plot_edit.make,
                                                  plot_equal_memory.NAME: plot_equal_memory.make}

TIMINGS_FIELDS = ("figure", "status", "seconds", "message")


@dataclass
class FigureResult:
    """The outcome of one figure: ok (with its files) or failed (with the reason)."""

    name: str
    status: str
    seconds: float
    paths: list[Path]
    message: str = ""


def make_figure(name: str, ctx: FigureContext) -> list[Path]:
    """Make one figure by name, in the pinned style."""
    if name not in FIGURES:
        raise ValueError(f"unknown figure {name!r}; known: {', '.join(FIGURES)}")
    apply_style()
    return FIGURES[name](ctx)


def run_figures(ctx: FigureContext, only: Sequence[str] | None = None) -> list[FigureResult]:
    """Make the figures ``only`` (default all), timing each; a figure whose inputs are
    missing is recorded as failed with its reason and the others still run. Timings are
    upserted into ``<out_dir>/timings.csv``."""
    names = list(only) if only else list(FIGURES)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure(s) {', '.join(unknown)}; known: {', '.join(FIGURES)}")
    results = []
    for name in names:
        t0 = time.perf_counter()
        first = len(ctx.renders)
        try:
            paths = make_figure(name, ctx)
            done = ctx.renders[first:]
            note = ""
            if done and all(r.cached for r in done):
                note = "renders from the cache (--no-cache to time them)"
            elif any(r.cached for r in done):
                note = "some renders from the cache"
            results.append(FigureResult(name, "ok", time.perf_counter() - t0, paths, note))
        except (FigureUnavailable, ResultsMissing) as e:
            results.append(FigureResult(name, "missing", time.perf_counter() - t0, [], str(e)))
        except (ValueError, RuntimeError, MemoryError) as e:
            # One broken figure (e.g. a scene without a light) must not stop the others.
            results.append(FigureResult(name, "error", time.perf_counter() - t0, [],
                                        f"{type(e).__name__}: {e}"))
    write_timings(Path(ctx.out_dir) / "timings.csv", results)
    write_gallery(Path(ctx.out_dir))
    return results


def write_timings(path: Path, results: Sequence[FigureResult]) -> None:
    """Upsert one row per figure (name, status, seconds, message), sorted by figure."""
    rows: dict[str, dict[str, str]] = {}
    if path.exists():
        with path.open(newline="") as f:
            rows = {r["figure"]: r for r in csv.DictReader(f)}
    for r in results:
        rows[r.name] = {"figure": r.name, "status": r.status, "seconds": f"{r.seconds:.2f}",
                        "message": r.message}
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=TIMINGS_FIELDS, lineterminator="\n")
        w.writeheader()
        for k in sorted(rows):
            w.writerow({c: rows[k].get(c, "") for c in TIMINGS_FIELDS})


def _summary(fn: FigureFn) -> str:
    # A paper figure's module docstring describes it; a plot's function docstring does.
    mod = sys.modules.get(fn.__module__)
    text = mod.__doc__ if mod is not None and fn.__name__ == "make" else fn.__doc__
    return (text or "").strip().split("\n\n")[0].replace("\n", " ")


def write_gallery(out_dir: Path) -> Path:
    """``<out_dir>/README.md``: every registered figure whose PNG exists, in registry order,
    with its last render time from timings.csv; a figure not made yet is listed with why."""
    timings: dict[str, dict[str, str]] = {}
    tpath = out_dir / "timings.csv"
    if tpath.exists():
        with tpath.open(newline="") as f:
            timings = {r["figure"]: r for r in csv.DictReader(f)}
    lines = ["# Figures", "",
             "Regenerate with `make figures` (after `make bench` for the plots); each figure is "
             "one module in `harness/figures/` named after it. Times: last run, seconds "
             "(timings.csv says when renders came from the cache).", ""]
    for name, fn in FIGURES.items():
        doc = _summary(fn)
        t = timings.get(name, {})
        png = out_dir / f"{name}.png"
        if png.exists():
            secs = f" ({t['seconds']} s)" if t.get("status") == "ok" else ""
            lines += [f"## {name}{secs}", "", doc, "", f"![{name}]({name}.png)", ""]
            # Further pages of a plot with more panels than fit one figure.
            pages = {int(m.group(1)): q for q in out_dir.glob(f"{name}_p*.png")
                     if (m := re.fullmatch(rf"{re.escape(name)}_p(\d+)", q.stem))}
            for k in sorted(pages):
                lines += [f"![{pages[k].stem}]({pages[k].name})", ""]
        else:
            why = t.get("message") or "not generated yet"
            lines += [f"## {name}", "", doc, "", f"Not generated here: {why}", ""]
    path = out_dir / "README.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    return path


__all__ = ["FIGURES", "FigureContext", "FigureResult", "FigureUnavailable", "ResultsMissing",
           "make_figure", "run_figures", "write_gallery", "write_timings"]
