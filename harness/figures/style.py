"""The one place the figures' look is pinned: Agg backend, rcParams, method styles (as each
method declares them, ``Method.plot_style``), saving."""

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

# Colours and marks for a method that declares none (a plug-in: ``Method.plot_style``), none
# of them a colour the built-in methods declare.
_EXTRA = ["#17becf", "#e377c2", "#7f7f7f", "#bcbd22", "#393b79", "#637939", "#843c39",
          "#7b4173"]
_EXTRA_MARKERS = ["D", "X", "*", "h", "p", "<", ">", "d"]


def _name_hash(name: str) -> int:
    # crc32, not hash(): Python salts str hashes per process, and a plug-in must look the
    # same in every run and every figure.
    return zlib.crc32(name.encode("utf-8"))


def _declared_style(name: str) -> dict[str, object]:
    """The method's ``plot_style`` as its class declares it ({} for a name the registry does
    not know, or where this module runs alone, without the package: a test's fresh
    process)."""
    try:
        from ..declared import declared
    except ImportError:
        return {}
    return dict(declared(name, "plot_style", {}) or {})


def auto_style(name: str) -> dict[str, object]:
    """Colour and marks derived from the name alone (8 colours x 8 markers), the same in
    every figure and every run: the style of a method declaring none."""
    h = _name_hash(name)
    return {"color": _EXTRA[h % len(_EXTRA)],
            "marker": _EXTRA_MARKERS[(h // len(_EXTRA)) % len(_EXTRA_MARKERS)],
            "ms": 4.5, "lw": 1.4, "alpha": 1.0, "zorder": 3}


def method_style(name: str) -> dict[str, object]:
    """Colour and marks of a method's lines (matplotlib keyword arguments): what its class
    declares in ``plot_style``, over ``auto_style(name)`` for every key it leaves out (all
    of them for a plug-in declaring none)."""
    return {**auto_style(name), **_declared_style(name)}


def apply_style() -> None:
    """Reset matplotlib to its defaults, then apply the pinned ``RC``."""
    matplotlib.rcdefaults()
    matplotlib.rcParams.update(RC)


def method_color(name: str) -> str:
    """The colour of a method (``method_style``'s)."""
    return str(method_style(name)["color"])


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
