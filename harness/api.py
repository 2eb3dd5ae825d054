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

    from ..methods.base import check_level, check_threads, core_tracer_args
    from ..methods.pretess import _pretess
    from ..methods.pretess.method import check_memory

    if not isinstance(scene, Scene):
        raise ValueError(f"scene: expected a Scene, got {type(scene).__name__}")
    lv = check_level(N, scene.num_faces)
    levels = np.full(scene.num_faces, lv, np.int32) if isinstance(lv, int) else lv
    check_memory(levels, len(scene.vertices))
    t = _pretess.tessellate(**core_tracer_args(scene, levels), threads=check_threads(threads))
    offset = np.asarray(t["face_offset"], np.int64)
    base_face = np.repeat(np.arange(scene.num_faces, dtype=np.int32), np.diff(offset))
    return trimesh.Trimesh(np.asarray(t["vertices"], np.float64), np.asarray(t["indices"]),
                           face_attributes={"base_face": base_face}, process=False)


__all__ = [
    "BuildStats",
    "Camera",
    "Hits",
    "Method",
    "Rays",
    "Scene",
    "method",
    "method_names",
    "rays",
    "register",
    "render",
    "scene",
    "scene_names",
    "tessellate",
]
