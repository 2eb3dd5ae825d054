"""Named scene generators: ``make_scene(name, **params)``; one module per scene family.

Scenes are cached on disk (``cache.py``): a second ``make_scene`` with the same parameters
loads the arrays instead of regenerating them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..mesh_io import file_fingerprints
from ..scene import Scene
from ..validation import check_params
from . import cache
from .bunny import bunny
from .icosphere import icosphere
from .mesh import mesh
from .pottery import pottery
from .smoothed import bumpy, icosphere_smooth
from .terrain import terrain
from .texture_plane import texture_plane

SCENES: dict[str, Callable[..., Scene]] = {
    "icosphere": icosphere,
    "icosphere-smooth": icosphere_smooth,
    "bumpy": bumpy,
    "pottery": pottery,
    "terrain": terrain,
    "bunny": bunny,
    "texture-plane": texture_plane,
    "mesh": mesh,
}


def make_scene(name: str, use_cache: bool = True, **params: Any) -> Scene:
    """Build the named scene with its default parameters overridden by ``params``; with
    ``use_cache`` read it from / write it to the scene cache."""
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r}; known: {', '.join(sorted(SCENES))}")
    fn = SCENES[name]
    # Checked here, before the cache is looked at: an unknown name lists the known ones, a
    # bad value names the parameter (``scene 'icosphere': radius: must be a number``).
    params = check_params(f"scene {name!r}", fn, params)
    full = cache.full_params(fn, params)
    # Files (a mesh, a height map) enter the key by content, so editing one misses the cache.
    path = cache.cache_path(name, file_fingerprints(full), fn) if use_cache else None
    if path is not None:
        sc = cache.load(path)
        if sc is not None:
            return sc
    sc = fn(**params)
    if path is not None:
        try:
            cache.save(path, sc)
        except OSError:  # a read-only checkout still gets its scene
            pass
    return sc
