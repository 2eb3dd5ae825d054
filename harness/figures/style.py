"""The one place the figures' look is pinned: Agg backend, rcParams, method colours, saving."""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import Any, Protocol

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# Explicit, so that a user's matplotlibrc cannot change the committed figures.
RC: dict[str, object] = {
    "font.family": "DejaVu Sans",
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 9.0,
    "legend.fontsize": 8.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.6,
    "lines.markersize": 5.0,
    "figure.dpi": 100,
    "savefig.dpi": 150,
    "savefig.bbox": "tight",
    "savefig.pad_inches": 0.05,
    "figure.facecolor": "white",
    "savefig.facecolor": "white",
    "image.interpolation": "nearest",
    "pdf.fonttype": 42,
    "axes.prop_cycle": matplotlib.cycler(color=[
        "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf"]),
}

# Fixed colours for the project's methods, so a method looks the same in every plot.
METHOD_COLORS: dict[str, str] = {"direct": "#1f77b4", "pretess": "#d62728", "march": "#2ca02c",
                                  "hier": "#ff7f0e", "hierstore": "#9467bd",
                                  "cache": "#8c564b"}
# Colours and marks for any other method (a plug-in), none of them a built-in's colour.
_EXTRA = ["#17becf", "#e377c2", "#7f7f7f", "#bcbd22", "#393b79", "#637939", "#843c39",
          "#7b4173"]
_EXTRA_MARKERS = ["D", "X", "*", "h", "p", "<", ">", "d"]


# Marks per method. direct is drawn wide and translucent beneath the others, so that where
# pretess (the same micro-surface) or march (the same memory) lies on top of it, both show.
METHOD_MARKS: dict[str, dict[str, object]] = {
    "direct": {"marker": "o", "ms": 8.0, "lw": 3.2, "alpha": 0.5, "zorder": 2},
    "pretess": {"marker": "s", "ms": 4.0, "lw": 1.4, "alpha": 1.0, "zorder": 3},
    "march": {"marker": "^", "ms": 4.5, "lw": 1.4, "alpha": 1.0, "zorder": 3},
    "hier": {"marker": "v", "ms": 4.5, "lw": 1.4, "alpha": 1.0, "zorder": 3},
    "hierstore": {"marker": "P", "ms": 4.5, "lw": 1.4, "alpha": 1.0, "zorder": 3},
    "cache": {"marker": "D", "ms": 4.0, "lw": 1.4, "alpha": 1.0, "zorder": 3},
}


def _name_hash(name: str) -> int:
    # crc32, not hash(): Python salts str hashes per process, and a plug-in must look the
    # same in every run and every figure.
    return zlib.crc32(name.encode("utf-8"))


def method_style(name: str) -> dict[str, object]:
    """Colour and marks of a method's lines (matplotlib keyword arguments): fixed for the
    built-in methods; for any other name (a plug-in) derived from the name alone, so that it
    is the same in every figure and every run (8 colours x 8 markers)."""
    if name in METHOD_MARKS:
        return {"color": method_color(name), **METHOD_MARKS[name]}
    marker = _EXTRA_MARKERS[(_name_hash(name) // len(_EXTRA)) % len(_EXTRA_MARKERS)]
    return {"color": method_color(name), "marker": marker, "ms": 4.5, "lw": 1.4,
            "alpha": 1.0, "zorder": 3}


def apply_style() -> None:
    """Reset matplotlib to its defaults, then apply the pinned ``RC``."""
    matplotlib.rcdefaults()
    matplotlib.rcParams.update(RC)


def method_color(name: str) -> str:
    """The colour of a method: fixed for the built-in ones, stable by name for others."""
    if name in METHOD_COLORS:
        return METHOD_COLORS[name]
    return _EXTRA[_name_hash(name) % len(_EXTRA)]


class _Target(Protocol):
    out_dir: Path
    formats: tuple[str, ...]
    dpi: int | None
    kept_figures: list[Any] | None


def save_figure(fig: plt.Figure, name: str, ctx: _Target, tight: bool = True) -> list[Path]:
    """Write ``fig`` as ``<ctx.out_dir>/<name>.<fmt>`` for each of ``ctx.formats`` (PNG and
    PDF by default), close it (or, where ``ctx.kept_figures`` is a list, keep it open there,
    for a test to measure), return the paths. ``tight`` crops the page to what is drawn
    (the pinned style's default); without it, the page is the figure's size."""
    out = Path(ctx.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in ctx.formats:
        p = out / f"{name}.{fmt}"
        # No creation date or producer, so that an unchanged figure regenerates identically.
        meta = {"Software": None} if fmt == "png" else {"CreationDate": None, "Producer": None}
        with matplotlib.rc_context({} if tight else {"savefig.bbox": "standard"}):
            fig.savefig(p, metadata=meta, dpi=ctx.dpi if fmt == "png" else None)
        paths.append(p)
    kept = getattr(ctx, "kept_figures", None)
    if kept is not None:
        kept.append(fig)
    else:
        plt.close(fig)
    return paths
