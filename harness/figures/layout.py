"""How the comparison plots stay readable at 100 %: panel titles wrapped to ~30 characters,
at most ``MAX_PANELS`` panels per figure (more become pages), axis ticks as plain numbers (N as
integers, bytes in IEC units), one legend per figure fitted to its width, and no two texts
overlapping (tick labels and point labels that would touch another text are left out, using
matplotlib's own renderer to measure them)."""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeVar

import matplotlib.ticker as mticker
import numpy as np
from matplotlib.artist import Artist
from matplotlib.lines import Line2D
from matplotlib.text import Text
from matplotlib.transforms import Bbox

from ..units import bytes_tick_formatter
from .style import plt, save_figure

# A panel title's line length and line count per key part (scene, ray set, ...).
TITLE_CHARS = 30
TITLE_LINES = 2
# Panels per figure; a plot with more is split into pages (<name>.png, <name>_p2.png, ...).
MAX_PANELS = 6
PANEL_W, PANEL_H = 3.8, 3.0
COLS = 3
# The widest figure any plot makes (inches), legend and notes included.
MAX_WIDTH_IN = COLS * PANEL_W + 0.6
LEGEND_CHARS = 34
# Pixels of air kept between two texts when deciding that they do not touch.
PAD_PX = 2.0

K = TypeVar("K")


# -- titles ------------------------------------------------------------------------------------
def short(text: str, width: int = TITLE_CHARS, lines: int = TITLE_LINES) -> str:
    """``text`` wrapped to ``width`` characters on at most ``lines`` lines. Longer text keeps
    its head and its tail, cut in the middle ("mesh {...", "... torus.obj"), since labels
    that differ tend to differ at the end (a file name, a last parameter)."""
    text = " ".join(str(text).split())
    wrapped = textwrap.wrap(text, width, break_on_hyphens=False)
    if len(wrapped) <= lines:
        return "\n".join(wrapped)
    head = wrapped[:lines - 1]
    tail = text[-(width - 4):].lstrip()
    return "\n".join([*head, f"... {tail}"])


def title_of(key: Sequence[Any]) -> str:
    """A panel title from its key: each part (scene label, ray set label, ...) on its own
    line(s), wrapped to ~30 characters, so that a panel title is never wider than its panel."""
    return "\n".join(short(str(k)) for k in key if str(k) != "")


# -- pages of panels ---------------------------------------------------------------------------
def paginate(groups: Sequence[tuple[tuple[Any, ...], K]], max_panels: int = MAX_PANELS
             ) -> list[list[tuple[tuple[Any, ...], K]]]:
    """The panels split into pages of at most ``max_panels``, about as many on each: the
    panels of one scene (the first key part) stay on one page where they fit, and a scene
    with more panels gets pages of its own, as even as can be."""
    blocks: list[list[tuple[tuple[Any, ...], K]]] = []
    for item in groups:
        if blocks and blocks[-1][0][0][:1] == item[0][:1]:
            blocks[-1].append(item)
        else:
            blocks.append([item])
    # Fill pages to an even share of the panels, not to the maximum (7 panels: 4 + 3).
    share = -(-len(groups) // max(1, -(-len(groups) // max_panels)))
    pages: list[list[tuple[tuple[Any, ...], K]]] = []
    cur: list[tuple[tuple[Any, ...], K]] = []
    for block in blocks:
        if len(block) > max_panels:
            if cur:
                pages.append(cur)
                cur = []
            n = -(-len(block) // max_panels)
            size = -(-len(block) // n)
            pages += [block[i:i + size] for i in range(0, len(block), size)]
            continue
        if cur and len(cur) + len(block) > share:
            pages.append(cur)
            cur = []
        cur += block
    if cur:
        pages.append(cur)
    return pages


def panel_grid(keys: Sequence[Any], w: float = PANEL_W, h: float = PANEL_H
               ) -> tuple[plt.Figure, list[plt.Axes]]:
    """A figure with one panel per key, three to a row, room below for the legend."""
    n = max(len(keys), 1)
    cols = min(COLS, n)
    rows = -(-n // cols)
    # Height for the panels and the figure's title; fit_legend adds the legend's.
    fig, axes = plt.subplots(rows, cols, figsize=(w * cols, h * rows + 0.4), squeeze=False,
                             layout="constrained")
    flat = list(axes.ravel())
    for ax in flat[len(keys):]:
        ax.set_visible(False)
    return fig, flat[:len(keys)]


def page_names(name: str, n: int) -> list[str]:
    """File stems of a plot's pages: ``name``, ``name_p2``, ..."""
    return [name if i == 0 else f"{name}_p{i + 1}" for i in range(n)]


def save_pages(figs: Sequence[plt.Figure], name: str, ctx: Any) -> list[Path]:
    """Declutter and save each page; pages a previous run left beyond this run's count are
    deleted, so that a gallery never shows a stale page."""
    paths: list[Path] = []
    names = page_names(name, len(figs))
    for fig, stem in zip(figs, names, strict=True):
        declutter(fig)
        # declutter's last draw placed everything; freezing the layout spares every later
        # draw (each format) its constrained-layout pass, the costliest part of a draw.
        fig.set_layout_engine(None)
        # Not cropped to the drawn texts: the page is its figure, so its width is the
        # figure's, whatever the labels (and one draw fewer).
        paths += save_figure(fig, stem, ctx, tight=False)
    out = Path(ctx.out_dir)
    for fmt in ctx.formats:
        for old in out.glob(f"{name}_p*.{fmt}"):
            if re.fullmatch(rf"{re.escape(name)}_p\d+", old.stem) and old.stem not in names:
                old.unlink()
    return paths


# -- ticks -------------------------------------------------------------------------------------
_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075"
                             "\u2076\u2077\u2078\u2079")


def plain_number(t: float) -> str:
    """A tick value as people write it: 1000 (not 1e+03), 0.05, 2.5; below 0.001 as a power
    of ten in plain text, 5×10⁻⁶ (never 5.0e-06)."""
    if t == 0:
        return "0"
    a = abs(t)
    if a >= 1:
        return f"{t:.0f}" if a >= 100 or float(t).is_integer() else f"{t:.3g}"
    if a >= 1e-3:
        return f"{t:.3g}"
    exp = math.floor(math.log10(a) + 1e-9)
    mant = f"{t / 10.0 ** exp:.2g}"
    power = f"10{str(exp).translate(_SUPERSCRIPT)}"
    return power if mant == "1" else (f"-{power}" if mant == "-1" else f"{mant}\u00d7{power}")


def _axis(ax: plt.Axes, axis: str) -> Any:
    return ax.xaxis if axis == "x" else ax.yaxis


def _lim(ax: plt.Axes, axis: str) -> tuple[float, float]:
    lo, hi = ax.get_xlim() if axis == "x" else ax.get_ylim()
    return min(lo, hi), max(lo, hi)


def level_ticks(ax: plt.Axes, axis: str, values: np.ndarray) -> None:
    """A log-2 axis of N with ticks at the swept levels as plain integers, thinned so that
    they sit at least a sixth of the range apart (``declutter`` then drops any that touch)."""
    a = _axis(ax, axis)
    (ax.set_xscale if axis == "x" else ax.set_yscale)("log", base=2)
    v = np.unique(np.asarray(values, dtype=float))
    v = v[np.isfinite(v) & (v > 0)]
    if len(v):
        span = max(np.log10(v.max() / v.min()), 1e-9) if len(v) > 1 else 1.0
        kept = [v[0]]
        for x in v[1:]:
            if np.log10(x / kept[-1]) >= span / 6:
                kept.append(x)
        a.set_major_locator(mticker.FixedLocator(kept))
    a.set_major_formatter(mticker.FuncFormatter(lambda t, _: plain_number(t)))
    a.set_minor_locator(mticker.NullLocator())


def value_ticks(ax: plt.Axes, axis: str) -> None:
    """Readable ticks on a log axis of speeds, times or counts: plain numbers (1000, 0.05)
    over up to three decades; beyond that, powers of ten (10^-6 written as a superscript)."""
    a = _axis(ax, axis)
    lo, hi = _lim(ax, axis)
    if not (lo > 0 and hi > lo):
        return
    if hi / lo < 10:
        ticks = [t for t in mticker.MaxNLocator(nbins=4).tick_values(lo, hi) if lo <= t <= hi
                 and t > 0]
        a.set_major_locator(mticker.FixedLocator(ticks))
    elif hi / lo < 1000:
        a.set_major_locator(mticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    else:
        a.set_major_locator(mticker.LogLocator(base=10, numticks=8))
        big = lo >= 1e-3 and hi <= 1e6
        a.set_major_formatter(mticker.FuncFormatter(lambda t, _: plain_number(t)) if big
                              else mticker.LogFormatterSciNotation())
        a.set_minor_locator(mticker.NullLocator())
        a.set_minor_formatter(mticker.NullFormatter())
        return
    a.set_major_formatter(mticker.FuncFormatter(lambda t, _: plain_number(t)))
    a.set_minor_locator(mticker.NullLocator())


def bytes_ticks(ax: plt.Axes, axis: str, max_ticks: int = 6) -> None:
    """A log axis of bytes with ticks at powers of two a whole number of bits apart (1, 2, 4,
    5, 10, 20 bits: 1 KiB, 32 KiB, 1 MiB, ...; the fewest bits that give at most six),
    written in IEC units on every tick; a range under two octaves is widened to the powers
    of two around it (and halves added), so that every panel has at least two labelled
    ticks."""
    a = _axis(ax, axis)
    lo, hi = _lim(ax, axis)
    if not (lo > 0 and hi > lo):
        return
    k0, k1 = math.ceil(math.log2(lo) - 1e-9), math.floor(math.log2(hi) + 1e-9)
    if k1 - k0 < 1:
        k0, k1 = math.floor(math.log2(lo)), max(math.ceil(math.log2(hi)),
                                               math.floor(math.log2(lo)) + 1)
        lo, hi = 2.0 ** k0, 2.0 ** k1
        (ax.set_xlim if axis == "x" else ax.set_ylim)(lo, hi)
    for step in (1, 2, 4, 5, 10, 20, 30):
        ks = [k for k in range(k0, k1 + 1) if k % step == 0]
        if len(ks) <= max_ticks:
            break
    if len(ks) < 2:
        ks = list(range(k0, k1 + 1))
    ticks = [2.0 ** k for k in ks]
    if k1 - k0 <= 2:
        ticks += [1.5 * 2.0 ** k for k in range(k0 - 1, k1 + 1) if lo <= 1.5 * 2.0 ** k <= hi]
    a.set_major_locator(mticker.FixedLocator(sorted(ticks)))
    a.set_major_formatter(bytes_tick_formatter())
    a.set_minor_locator(mticker.NullLocator())
    a.set_minor_formatter(mticker.NullFormatter())


def finish_axes(ax: plt.Axes, title: str, xlabel: str, ylabel: str, logx: bool = True,
                logy: bool = True, x_values: np.ndarray | None = None, x_kind: str = "value",
                y_kind: str = "value") -> None:
    """Log scales, the title, the axis labels and readable ticks. An axis kind is ``level``
    (N: integer ticks at ``x_values``, given with them), ``bytes`` (IEC units) or ``value``
    (plain numbers)."""
    if x_values is not None and x_kind == "value":
        x_kind = "level"
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    for axis, kind, log in (("x", x_kind, logx), ("y", y_kind, logy)):
        if not log:
            continue
        if kind == "level":
            level_ticks(ax, axis, x_values if x_values is not None else np.array([]))
        elif kind == "bytes":
            bytes_ticks(ax, axis)
        else:
            value_ticks(ax, axis)


# -- legend ------------------------------------------------------------------------------------
THREADS_SUFFIX = re.compile(r"^(?P<base>.+), (?P<th>\d+(?:\.\d+)?) threads?$")


def _proxy(handle: Any) -> Line2D:
    """A legend handle with the colour and marker of ``handle`` and a solid line (or none
    for a scatter), so that one entry stands for a method at every thread count."""
    if isinstance(handle, Line2D):
        return Line2D([], [], color=handle.get_color(), marker=handle.get_marker(),
                      ms=handle.get_markersize(), lw=handle.get_linewidth(),
                      alpha=handle.get_alpha(), ls="-")
    color = handle.get_edgecolor()[0] if len(handle.get_edgecolor()) else "0.3"
    paths = handle.get_paths()
    marker = paths[0] if paths else "o"
    return Line2D([], [], color=color, marker=marker, ls="none", mfc=color, ms=5.0)


def legend_entries(axes: Sequence[plt.Axes], thread_keys: Sequence[tuple[str, Any]] = ()
                   ) -> tuple[list[Any], list[str]]:
    """The handles and labels of all panels, one per label; with ``thread_keys`` (label,
    handle) a label ending in ", <n> thread(s)" is merged into one entry for its method,
    and the thread counts get entries of their own (their line style or marker fill)."""
    seen: dict[str, Any] = {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    if not thread_keys:
        return list(seen.values()), list(seen)
    merged: dict[str, Any] = {}
    for lab, h in seen.items():
        m = THREADS_SUFFIX.match(lab)
        base = m.group("base") if m else lab
        if base not in merged:
            merged[base] = _proxy(h) if m else h
    labels = list(merged) + [lab for lab, _ in thread_keys]
    return list(merged.values()) + [h for _, h in thread_keys], labels


def thread_key_lines(styles: dict[float, str], marker_fill: bool = False
                     ) -> list[tuple[str, Any]]:
    """Legend entries for the thread counts: grey lines in each count's style (and, with
    ``marker_fill``, a filled mark for the largest count and hollow for the others)."""
    out = []
    for th, ls in sorted(styles.items(), reverse=True):
        kw: dict[str, Any] = {}
        if marker_fill:
            kw = {"marker": "o", "mfc": "0.35" if ls == "-" else "none", "ms": 5.0}
        out.append((f"{th:g} thread{'s' if th != 1 else ''}",
                    Line2D([], [], color="0.35", ls=ls, lw=1.4, **kw)))
    return out


def fit_legend(fig: plt.Figure, handles: Sequence[Any], labels: Sequence[str], note: str = ""
               ) -> None:
    """One legend for all panels, below them (so that no panel's data is covered), headed by
    ``note``; as many columns as fit the figure's width (labels wrapped to ~34 characters).
    Without entries, ``note`` alone under the panels. The figure's height grows by the
    legend's, so that the panels keep their size."""
    labels = [short(lab, LEGEND_CHARS, 2) for lab in labels]
    width = fig.get_figwidth() * fig.dpi
    renderer = fig.canvas.get_renderer()
    for ncol in range(min(4, len(handles)) or 1, 0, -1):
        leg = fig.legend(list(handles), list(labels), loc="outside lower center", ncol=ncol,
                         frameon=False, title=note or None, title_fontsize=7.5)
        if note:
            leg.get_title().set_color("0.25")
        # The legend's size needs no layout of the figure: measured without drawing it.
        box = leg.get_window_extent(renderer)
        if ncol == 1 or box.width <= 0.98 * width:
            fig.set_figheight(fig.get_figheight() + box.height / fig.dpi)
            return
        leg.remove()


def note_width(fig: plt.Figure) -> int:
    """Characters per line of a note under a figure (7.5 pt text) that fit its width."""
    return max(40, int(fig.get_figwidth() * 15))


# -- no two texts touch ------------------------------------------------------------------------
def _box(t: Artist, renderer: Any) -> Bbox | None:
    if not t.get_visible() or (isinstance(t, Text) and not t.get_text().strip()):
        return None
    b = t.get_window_extent(renderer)
    return b if b.width > 0 and b.height > 0 else None


def _touch(a: Bbox, b: Bbox, pad: float = PAD_PX) -> bool:
    return (a.x0 < b.x1 + pad and b.x0 < a.x1 + pad and a.y0 < b.y1 + pad
            and b.y0 < a.y1 + pad)


def shown_tick_labels(axis: Any, i: int) -> list[Text]:
    """The major tick labels of ``axis`` (0: x, 1: y) that are drawn, by value: non-empty and
    inside the view (matplotlib keeps labels of ticks beyond the limits, undrawn)."""
    lo, hi = sorted(axis.get_view_interval())
    tol = 1e-9 * max(abs(lo), abs(hi), 1e-300)
    out = [lab for lab in axis.get_majorticklabels()
           if lab.get_text().strip() and lo - tol <= lab.get_position()[i] <= hi + tol]
    return sorted(out, key=lambda lab: lab.get_position()[i])


def fixed_texts(fig: plt.Figure) -> list[Text]:
    """The texts that are never left out: titles, axis labels, legend entries and notes."""
    out: list[Text] = list(fig.texts)   # the figure's title is one of them
    for leg in fig.legends:
        out += [leg.get_title(), *leg.get_texts()]
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        out += [ax.title, ax._left_title, ax._right_title,
                ax.xaxis.label, ax.yaxis.label]
        if ax.get_legend() is not None:
            out += [ax.get_legend().get_title(), *ax.get_legend().get_texts()]
    return out


def declutter(fig: plt.Figure, rounds: int = 3) -> int:
    """Leave out tick labels and point labels that would touch another text, measured with
    the figure's renderer: first the fixed texts, then each axis's tick labels from the
    smallest value up, then point labels (``ax.texts``) in the order drawn, outside their
    panel or touching a kept text. Repeated until nothing changes (dropping ticks can move
    the layout). Returns how many labels were left out (summed over the rounds)."""
    dropped = 0
    for _ in range(rounds):
        # Layout and text sizes without rasterising anything (several times cheaper).
        fig.draw_without_rendering()
        r = fig.canvas.get_renderer()
        kept = [b for t in fixed_texts(fig) if (b := _box(t, r)) is not None]
        changed = 0
        axes = [ax for ax in fig.axes if ax.get_visible()]
        for ax in axes:
            for axis, i in ((ax.xaxis, 0), (ax.yaxis, 1)):
                labels = shown_tick_labels(axis, i)
                keep_locs, lost = [], False
                for lab in labels:
                    b = _box(lab, r)
                    if b is None:
                        continue
                    if any(_touch(b, k) for k in kept):
                        lost = True
                        continue
                    kept.append(b)
                    keep_locs.append(lab.get_position()[i])
                if lost:
                    axis.set_major_locator(mticker.FixedLocator(keep_locs))
                    changed += len(labels) - len(keep_locs)
        for ax in axes:
            frame = ax.get_window_extent(r)
            for t in ax.texts:
                b = _box(t, r)
                if b is None:
                    continue
                inside = (b.x0 >= frame.x0 and b.x1 <= frame.x1 and b.y0 >= frame.y0
                          and b.y1 <= frame.y1)
                if not inside or any(_touch(b, k) for k in kept):
                    t.set_visible(False)
                    changed += 1
                else:
                    kept.append(b)
        dropped += changed
        if not changed:
            break
    return dropped
