"""The public API facade, re-exported as ``dispbench``."""

from __future__ import annotations

from typing import Any

from ..datasets import SCENES, Camera, Rays, Scene
from ..methods import BuildStats, Hits, Method, register
from ..methods import names as method_names
from ..methods.registry import create as _create


def scene(name: str, **params: Any) -> Scene:
    """A named scene (``dispbench list`` shows them) with its parameters overridden."""
    from ..datasets import make_scene

    return make_scene(name, **params)


def method(name: str, **params: Any) -> Method:
    """A method by registry name (``direct``, ...) with its parameters, e.g. ``N=16``."""
    return _create(name, **params)


def scene_names() -> list[str]:
    """Names of the built-in scenes."""
    return sorted(SCENES)


__all__ = [
    "BuildStats",
    "Camera",
    "Hits",
    "Method",
    "Rays",
    "Scene",
    "method",
    "method_names",
    "register",
    "scene",
    "scene_names",
]
