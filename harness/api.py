"""The public API facade, re-exported as ``dispbench``."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..datasets import SCENES, Camera, Rays, Scene
from ..methods import BuildStats, Hits, Method, register
from ..methods import names as method_names
from ..methods.registry import create as _create


def scene(name: str, **params: Any) -> Scene:
    """A named scene (``dispbench list`` shows them) with its parameters overridden; your own
    mesh is ``scene("mesh", path="model.obj", displacement={...})``."""
    from ..datasets import make_scene

    return make_scene(name, **params)


def method(name: str, **params: Any) -> Method:
    """A method by registry name (``direct``, ...) with its parameters, e.g. ``N=16``."""
    return _create(name, **params)


def scene_names() -> list[str]:
    """Names of the built-in scenes."""
    return sorted(SCENES)


def rays(name: str, scene: Scene, **params: Any) -> Rays:
    """The named ray set for ``scene`` (``primary``, ``shadow``, ``ao``, ``random``,
    ``grazing``, ``inside``; ``dispbench list`` shows them). Hit-based sets take
    ``points=`` and ``normals=``, e.g. from ``hits.points(primary)`` and ``hits.normal``."""
    from ..datasets import make_rays

    return make_rays(name, scene, **params)


def render(scene: Scene | str, method: str, width: int = 320, height: int = 320,
           camera: Camera | Mapping[str, Any] | None = None, light: Any = None, *,
           spp: int = 4, seed: int = 0, mode: str = "ao", ao_rays: int = 2, threads: int = 0,
           out: str | Path | None = None, cache: bool = True, return_info: bool = False,
           **method_params: Any) -> Any:
    """An (H, W, 3) float image in [0, 1] of ``scene`` through ``method``.

    ``method_params`` go to the method (``N=16`` by default, or ``N="adaptive"`` for the
    scene's per-face levels); ``camera`` (a Camera or its dict) and ``light`` (a point)
    replace the scene's own; ``mode`` is ``"ao"``, ``"shade"`` or ``"normals"``; ``out``
    also writes a PNG. Seeded and cached (``.cache/renders``). With ``return_info`` the
    result is ``(image, RenderInfo)``.
    """
    from .render import render_with_info

    params = dict(method_params)
    N = params.pop("N", 16)
    img, info = render_with_info(scene, method, N, width, height, spp, seed, mode,
                                 ao_rays=ao_rays, threads=threads, method_params=params,
                                 cache=cache, out=out, camera=camera, light=light,
                                 progress=False)
    return (img, info) if return_info else img


def tessellate(scene: Scene, N: Any, threads: int = 0) -> Any:
    """The level-N micro-surface of ``scene`` as a welded ``trimesh.Trimesh`` (the same C++
    tessellator ``pretess`` traces), with the base face of each micro-triangle in
    ``mesh.face_attributes["base_face"]``; ``mesh.export("micro.ply")`` writes it for other
    renderers. ``N`` is an integer or one level per face. Refused (``MemoryError``) when it
    would not fit in memory."""
    import trimesh

    from ..methods.base import check_threads, core_tracer_args
    from ..methods.level import check_level, resolve_level
    from ..methods.pretess import _pretess
    from ..methods.pretess.method import check_memory

    if not isinstance(scene, Scene):
        raise ValueError(f"scene: expected a Scene, got {type(scene).__name__}")
    levels = resolve_level(check_level(N, scene.num_faces), scene)
    check_memory(levels, len(scene.vertices))
    t = _pretess.tessellate(**core_tracer_args(scene, levels), threads=check_threads(threads))
    offset = np.asarray(t["face_offset"], np.int64)
    base_face = np.repeat(np.arange(scene.num_faces, dtype=np.int32), np.diff(offset))
    return trimesh.Trimesh(np.asarray(t["vertices"], np.float64), np.asarray(t["indices"]),
                           face_attributes={"base_face": base_face}, process=False)


# Columns of load_results parsed from JSON text into dicts.
_JSON_COLUMNS = ("params", "scene_params", "rayset_params", "stats", "environment")
_FLOAT_COLUMNS = ("build_s", "trace_s_median", "trace_s_min", "trace_s_max", "mrays_per_s",
                  "hit_agreement", "false_hits", "false_misses", "t_err_p50", "t_err_p99",
                  "t_err_max", "normal_err_p50_deg", "normal_err_p99_deg", "wall_s")
_INT_COLUMNS = ("n_rays", "threads", "cores", "repeats", "warmup", "memory_bytes",
                "peak_rss_bytes", "rss_before_prepare_bytes", "micro_triangles",
                "n_common_hits")


def load_results(folder: str | Path = "results", all_sets: bool = False) -> Any:
    """The rows of ``folder/runs.csv`` as a typed pandas DataFrame.

    Columns: ``level`` (nullable Int64: the knob value, <NA> where the row uses one level per
    face), ``per_face`` (bool), ``knob_value`` (the text), times, rates and accuracy as
    float64, counts and bytes as nullable Int64, ``git_dirty`` as bool, ``date`` as a UTC
    datetime, the JSON columns (``params``, ``scene_params``, ``rayset_params``, ``stats``,
    ``environment``) parsed into dicts, counters (``mean_*``) as floats, and the labels the
    tables use (``scene_label``, ``rayset_label``, ``method_label``, ``set_label``). Only
    the folder's primary result set (one machine, one commit; the one its tables show) unless
    ``all_sets``, when ``primary`` says which rows are. An empty frame when there are no
    rows."""
    import json

    import pandas as pd

    from .tables import load_frame

    folder = Path(folder)
    if not (folder / "runs.csv").is_file():
        raise ValueError(f"load_results: no runs.csv in {folder}")
    df = load_frame(folder, all_sets=all_sets).copy()
    if df.empty:
        return df
    df = df.sort_values(["scene_label", "rayset_label", "method_label", "threads",
                         "knob_value_num"], na_position="last").reset_index(drop=True)
    df = df.drop(columns=["knob_value_num"])
    per_face = df["per_face"].astype(str).str.lower() == "true"
    level = pd.to_numeric(df["level"], errors="coerce").astype("Int64")
    df["level"] = level.mask(per_face)
    df["per_face"] = per_face.astype(bool)
    for c in _FLOAT_COLUMNS:
        if c in df.columns:
            df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
    for c in df.columns:
        if c.startswith("mean_"):
            df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
    for c in _INT_COLUMNS:
        if c in df.columns:
            df[c] = pd.to_numeric(df[c], errors="coerce").round().astype("Int64")
    df["git_dirty"] = df["git_dirty"].astype(str).str.lower() == "true"
    df["date"] = pd.to_datetime(df["date"].replace("", None), utc=True, errors="coerce")

    def parse(v: Any) -> dict[str, Any]:
        try:
            d = json.loads(v) if isinstance(v, str) and v else {}
        except json.JSONDecodeError:
            return {}
        return d if isinstance(d, dict) else {}
    for c in _JSON_COLUMNS:
        if c in df.columns:
            df[c] = [parse(v) for v in df[c]]
    return df


def bench(suite: str | Path | Mapping[str, Any], results: str | Path | None = None, *,
          force: bool = False, progress: bool = False, plugins: list[str] | None = None,
          cache: str | Path = ".cache", **selection: Any) -> Any:
    """Run a suite and return its rows as ``load_results`` types them.

    ``suite`` is a built-in name (``"quick"``), a path to a ``.toml`` file, or the suite's
    table as a dict (the TOML's content). ``results`` is the folder written to (default: as
    ``dispbench bench``: ``results`` for a built-in suite, ``dispbench-results/<name>``
    otherwise). ``selection`` filters like the command line: ``methods``, ``scenes``,
    ``raysets``, ``threads``, ``levels`` (lists; ``method``, ``scene``, ``rayset``, ``N``
    also accept one value). Finished runs of this machine and commit are not rerun unless
    ``force``. Returns the selected runs as measured by this machine and commit."""
    from .labels import set_label
    from .runner import Options, Selection, current_set, run_suite
    from .suite import default_results_dir, load_suite
    from .worker import import_plugins

    alias = {"method": "methods", "scene": "scenes", "rayset": "raysets", "N": "levels",
             "level": "levels", "thread": "threads"}
    sel: dict[str, list[Any]] = {}
    for k, v in selection.items():
        name = alias.get(k, k)
        if name not in ("methods", "scenes", "raysets", "threads", "levels"):
            raise ValueError(f"bench: unknown selection {k!r}; known: methods, scenes, "
                             "raysets, threads, levels")
        vals = list(v) if isinstance(v, (list, tuple, set)) else [v]
        sel[name] = [*sel.get(name, []), *vals]
    if "levels" in sel:
        sel["levels"] = [str(x) for x in sel["levels"]]
    import_plugins(list(plugins or []))
    s = load_suite(dict(suite) if isinstance(suite, Mapping) else str(suite))
    folder = Path(results) if results is not None else default_results_dir(s)
    opts = Options(results_dir=folder, cache_dir=Path(cache), force=force,
                   plugins=list(plugins or []), progress=progress)
    chosen = Selection(**sel)
    jobs = [j for j in s.jobs if chosen.keep(j)]
    if not jobs:
        from .bench_cli import empty_selection

        raise ValueError(empty_selection(s, chosen))
    run_suite(s, opts, chosen)
    _, here = current_set()
    keys = {j.run_key for j in jobs}
    df = load_results(folder, all_sets=True)
    mine = df["run_key"].isin(keys) & (df["set_label"] == set_label(here))
    return df[mine].reset_index(drop=True)


__all__ = [
    "BuildStats",
    "Camera",
    "Hits",
    "Method",
    "Rays",
    "Scene",
    "bench",
    "load_results",
    "method",
    "method_names",
    "rays",
    "register",
    "render",
    "scene",
    "scene_names",
    "tessellate",
]
