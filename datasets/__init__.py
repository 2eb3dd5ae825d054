"""The data floor: scenes, rays, displacement specs, scene and ray-set generators.

Imports no other part of dispbench.
"""

from .camera import Camera
from .displacement import SPEC_TYPES, compile_spec, normalize_spec
from .rays import Rays
from .raysets import RAYSETS, make_rays
from .scene import Scene, grid_barycentrics
from .scenes import SCENES, make_scene

__all__ = [
    "RAYSETS",
    "SCENES",
    "SPEC_TYPES",
    "Camera",
    "Rays",
    "Scene",
    "compile_spec",
    "grid_barycentrics",
    "make_rays",
    "make_scene",
    "normalize_spec",
]
