"""TEMPORARY stand-in ray sets, used only while ``dispbench.datasets.raysets`` does not exist.

The datasets floor owns the ray sets (registry ``RAYSETS``). Until it lands, the driver falls
back to these three seeded generators so that it can be run and tested. Delete this module
(and the fallback branch in ``references.ray_generator``) once ``datasets/raysets.py`` is in.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..datasets import Camera, Rays, Scene


def primary(scene: Scene, width: int = 64, height: int = 64) -> Rays:
    """One ray per pixel centre from the scene's camera."""
    return Camera(**scene.meta["camera"]).rays(int(width), int(height), name="primary")


def random(scene: Scene, n: int = 4096, seed: int = 1) -> Rays:
    """Incoherent rays: origins on a sphere of one scene size around the box centre, aimed at
    uniform points of the bounding box (so most of them meet the surface)."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.vertices.min(axis=0), scene.vertices.max(axis=0)
    centre = 0.5 * (lo + hi)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    o = centre + scene.size * u
    target = lo + rng.random((n, 3)) * (hi - lo)
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return Rays.make(o, d, name="random")


def inside(scene: Scene, n: int = 4096, seed: int = 2) -> Rays:
    """Uniform directions from the scene's inside point (closed scenes only)."""
    if not scene.meta.get("closed") or "inside_point" not in scene.meta:
        raise ValueError(f"rayset 'inside': scene {scene.name!r} is not closed "
                         "(needs meta['closed'] and meta['inside_point'])")
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to(np.asarray(scene.meta["inside_point"], np.float64), d.shape)
    return Rays.make(o, d, name="inside")


RAYSETS: dict[str, Callable[..., Rays]] = {"primary": primary, "random": random,
                                           "inside": inside}
