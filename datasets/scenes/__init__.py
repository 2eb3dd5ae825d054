"""Named scene generators: ``make_scene(name, **params)``; one module per scene family."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..scene import Scene
from .icosphere import icosphere

SCENES: dict[str, Callable[..., Scene]] = {
    "icosphere": icosphere,
}


def make_scene(name: str, **params: Any) -> Scene:
    """Build the named scene with its default parameters overridden by ``params``."""
    if name not in SCENES:
        raise ValueError(f"unknown scene {name!r}; known: {', '.join(sorted(SCENES))}")
    try:
        return SCENES[name](**params)
    except TypeError as e:
        raise ValueError(f"scene {name!r}: {e}") from None
