"""What every figure shares: its context (where results are, where figures go, render sizes),
the errors that name what is missing, the results loader and the render helper."""

from __future__ import annotations

import json
import textwrap
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ...datasets import SCENES, Scene, make_scene
from ...methods import registry
from ..render import RenderInfo, render_with_info
from ..units import bytes_per_micro_triangle as _bytes_per_tri
from ..units import human_bytes

SUITE_HINT = "run `make bench` (or `dispbench bench --suite default`) first"


class ResultsMissing(RuntimeError):
    """The results a plot reads are absent; the message names the suite to run."""


class FigureUnavailable(RuntimeError):
    """A figure needs a scene or method that is not registered in this installation."""


@dataclass
class FigureContext:
    """Inputs of every figure function."""

    results_dir: Path = Path("results")
    out_dir: Path = Path("results/figures")
    width: int = 320
    height: int = 320
    spp: int = 4
    ao_rays: int = 2
    seed: int = 0
    threads: int = 0
    cache_dir: Path | None = None
    progress: bool = True
    cache: bool = True            # reuse cached renders (.cache/renders)
    formats: tuple[str, ...] = ("png", "pdf")
    dpi: int | None = None        # PNG resolution; None: the pinned style's savefig.dpi
    notes: list[str] = field(default_factory=list)
    # Per plot: rows of runs.csv read, and the rows not drawn by reason (shown on the figure).
    rows_read: dict[str, int] = field(default_factory=dict)
    not_drawn: dict[str, Counter[str]] = field(default_factory=dict)
    merged: dict[str, int] = field(default_factory=dict)
    renders: list[RenderInfo] = field(default_factory=list)   # every render made, in order
    # A list: every saved figure is kept open in it (for tests to measure); None: closed.
    kept_figures: list[Any] | None = None

    @property
    def runs_csv(self) -> Path:
        """The results file the comparison plots read."""
        return Path(self.results_dir) / "runs.csv"


def require_scene(figure: str, name: str, **params: Any) -> Scene:
    """The named scene, or ``FigureUnavailable`` naming what is missing."""
    if name not in SCENES:
        raise FigureUnavailable(
            f"{figure} needs the scene {name!r}, which is not registered here (known: "
            f"{', '.join(sorted(SCENES))})")
    return make_scene(name, **params)


def require_method(figure: str, name: str) -> None:
    """Raise ``FigureUnavailable`` unless the method is registered."""
    if name not in registry.names():
        raise FigureUnavailable(
            f"{figure} needs the method {name!r}, which is not registered here (known: "
            f"{', '.join(registry.names())})")


def render_scene(ctx: FigureContext, scene: Scene, method: str, N: Any,
                 width: int | None = None, height: int | None = None,
                 spp: int | None = None, mode: str = "ao") -> tuple[np.ndarray, RenderInfo]:
    """A cached render at the context's sizes (overridable per figure)."""
    img, info = render_with_info(
        scene, method, N, width or ctx.width, height or ctx.height, spp or ctx.spp, ctx.seed,
        mode, ao_rays=ctx.ao_rays, threads=ctx.threads, cache=ctx.cache,
        cache_dir=ctx.cache_dir, progress=ctx.progress)
    ctx.renders.append(info)
    return img, info


# The columns ``tables.load_frame`` needs to label a row's experiment (every runs.csv the
# harness writes has them).
FRAME_COLUMNS = ("method", "knob", "knob_value", "params", "scene", "scene_params", "rayset",
                 "rayset_params", "status", "date")
OTHER_SET = "of other machines, commits or trees (reported apart)"


def experiment_frame(results_dir: Path, what: str = "figures") -> tuple[pd.DataFrame, int]:
    """The rows every figure draws from, and how many rows runs.csv holds in all.

    The rows come from ``tables.load_frame``, so that figures and tables agree on which rows
    form one experiment and on its labels (``scene_label``, ``rayset_label``: the scene and
    the ray set with their parameters); where ``load_frame`` keeps only one consistent set
    (one machine and commit), the rows it leaves out are the difference of the two counts.
    """
    from ..results import read_rows
    from ..tables import load_frame

    path = Path(results_dir) / "runs.csv"
    if not path.exists():
        raise ResultsMissing(f"{what}: {path} not found; {SUITE_HINT}")
    rows = read_rows(path)
    have = set(rows[0]) if rows else set()
    missing = [c for c in FRAME_COLUMNS if c not in have]
    if rows and missing:
        raise ResultsMissing(f"{what}: {path} has no column(s) {', '.join(missing)}, which "
                             f"label a row's experiment; {SUITE_HINT}")
    df = load_frame(Path(results_dir))
    return df, len(rows)


def load_runs(ctx: FigureContext, need: tuple[str, ...], what: str) -> pd.DataFrame:
    """The ``ok`` rows of runs.csv holding the columns ``need`` (else ``ResultsMissing``),
    as ``experiment_frame`` gives them (with ``scene_label`` and ``rayset_label``).

    Optional columns may be absent; every row not returned is counted in ``ctx.not_drawn``
    by reason.
    """
    path = ctx.runs_csv
    df, total = experiment_frame(ctx.results_dir, what)
    missing = [c for c in need if c not in df.columns]
    if df.empty or missing:
        raise ResultsMissing(f"{what}: {path} has no column(s) {', '.join(missing or need)}; "
                             f"{SUITE_HINT}")
    ctx.rows_read[what] = total
    dropped = ctx.not_drawn.setdefault(what, Counter())
    if total > len(df):
        dropped[OTHER_SET] += total - len(df)
    bad = df["status"].astype(str) != "ok"
    dropped.update(df.loc[bad, "status"].astype(str))
    df = df[~bad]
    for c in need:
        if c not in ("method", "knob", "scene", "rayset", "params", "status", "reason"):
            has = pd.to_numeric(df[c], errors="coerce").notna()
            if (~has).any():
                dropped[f"no {c}"] += int((~has).sum())
            df = df[has]
    if df.empty:
        raise ResultsMissing(f"{what}: {path} has no ok rows with {', '.join(need)}; "
                             f"{SUITE_HINT}")
    return df.copy()


def method_variant(method: str, knob: str, params: Any) -> str:
    """The method with the parameters that make it another configuration, not another
    point of its sweep: ``cache budget_fraction=0.05 keep=True``; the plain name when it
    has none (the knob, the thread count and N are the sweep's axes, not the variant's)."""
    try:
        p = json.loads(params) if isinstance(params, str) and params else {}
    except json.JSONDecodeError:
        p = {}
    if not isinstance(p, dict):
        p = {}
    extra = {k: v for k, v in p.items() if k not in (knob, "threads", "N")}
    return " ".join([str(method), *(f"{k}={v}" for k, v in sorted(extra.items()))])


def level_column(df: pd.DataFrame) -> pd.Series:
    """The detail level N of each row: knob_value where knob is N, else params' "N"."""
    N = pd.Series(np.nan, index=df.index, dtype=float)
    if "knob" in df.columns and "knob_value" in df.columns:
        is_n = df["knob"].astype(str) == "N"
        N[is_n] = pd.to_numeric(df.loc[is_n, "knob_value"], errors="coerce")
    if "params" in df.columns:
        for i, p in df["params"].items():
            if np.isnan(N[i]) and isinstance(p, str):
                try:
                    v = json.loads(p).get("N")
                except (ValueError, AttributeError):
                    v = None
                if isinstance(v, (int, float)):
                    N[i] = float(v)
    return N


def bytes_per_micro_triangle(ctx: FigureContext) -> tuple[float, str]:
    """Stored bytes per micro-triangle and its source (harness/units.py), from the results."""
    path = ctx.runs_csv
    df = experiment_frame(ctx.results_dir)[0] if path.exists() else None
    return _bytes_per_tri(df, str(path))


def human_count(n: float) -> str:
    """29952000 -> '3.0e+07' style with words for readability: '30.0 million'."""
    for div, word in ((1e12, "trillion"), (1e9, "billion"), (1e6, "million")):
        if n >= div:
            return f"{n / div:.3g} {word}"
    return f"{int(n):,}"


def render_levels(ctx: FigureContext, name: str, scene_name: str, levels: tuple[int, ...],
                  title: str, method: str | None = None) -> list[Path]:
    """One render of a registered scene per level side by side, titled with N and the
    micro-triangle count (``FigureUnavailable`` naming the scene or method if missing);
    ``method`` defaults to the reference method (``declared.reference_pair``)."""
    from ..declared import reference_pair
    from .style import plt, save_figure

    method = method or reference_pair()[0]
    require_method(name, method)
    scene = require_scene(name, scene_name)
    fig, axes = plt.subplots(1, len(levels), figsize=(3.0 * len(levels), 3.35))
    for ax, N in zip(np.atleast_1d(axes), levels, strict=True):
        img, info = render_scene(ctx, scene, method, N)
        ax.imshow(img)
        ax.set_title(f"N = {N}  ({human_count(info.micro_triangles)} micro-triangles)")
        ax.set_axis_off()
    fig.suptitle(title)
    return save_figure(fig, name, ctx)


def render_with_caption(ctx: FigureContext, name: str, scene: Scene, N: Any, title: str,
                        width: int, height: int, spp: int, mode: str = "ao",
                        method: str | None = None) -> list[Path]:
    """A render by ``method`` (default: the reference method, ``declared.reference_pair``)
    with the paper's memory caption: micro-triangles represented, the memory the method
    used, and the memory storing the micro-triangles would need."""
    from ..declared import reference_pair
    from .style import plt, save_figure

    method = method or reference_pair()[0]
    img, info = render_scene(ctx, scene, method, N, width, height, spp, mode)
    bpt, source = bytes_per_micro_triangle(ctx)
    caption = (
        f"{scene.num_faces:,} base triangles, {human_count(info.micro_triangles)} micro-"
        f"triangles represented; {method} used {human_bytes(info.memory_bytes)}; storing them "
        f"would need {human_bytes(info.micro_triangles * bpt)} ({source}).")
    # Wrapped here, not by matplotlib (whose wrap cuts text at the figure's edge), with room
    # below the image for every line.
    lines = textwrap.wrap(caption, 88)
    img_h, cap_h, title_h = 6.4 * height / width, 0.2 + 0.16 * len(lines), 0.4
    H = img_h + cap_h + title_h
    fig = plt.figure(figsize=(6.4, H))
    ax = fig.add_axes((0, cap_h / H, 1, img_h / H))
    ax.imshow(img)
    ax.set_axis_off()
    ax.set_title(title)
    fig.text(0.5, cap_h / H / 2, "\n".join(lines), ha="center", va="center", fontsize=8)
    ctx.notes.append(f"{name}: {caption}")
    return save_figure(fig, name, ctx)
