"""The detail level N: checked once here, resolved per scene in one function.

A level is what a user or a suite gives as ``N``:

- an integer in [1, ``MAX_LEVEL``] (the same level on every face),
- one level per face (a list or array of F such integers),
- ``"per-face"``: the scene's own ``meta["N_per_face"]`` (terrain's adaptive levels),
- ``"screen"``: per face from the scene's camera (``datasets.screen.screen_levels``).

``check_level`` is the one Python check (every refusal names the field and, per face, the
index: ``N[5] = 4294967299 exceeds ...``); ``resolve_level`` turns a checked level into the
(F,) int32 array a C++ tracer takes for one scene, and is the only place the named levels are
looked up. The C++ side checks the array once more where it enters a tracer (``bind::
LeveledScene``, methods/core/src/tracer_binding.hpp), which is what guards the raw bindings.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..datasets.validation import MAX_LEVEL, check_int, check_int_array

# The scene's meta["N_per_face"] (a suite's knob value, a runs.csv row's knob_value).
PER_FACE = "per-face"
# Per face from the scene's camera, micro-edges about a pixel (datasets/screen.py).
SCREEN = "screen"
NAMED = (PER_FACE, SCREEN)

# A checked level: an int, an (F,) int array, or one of NAMED.
Level = int | np.ndarray | str


def check_level(N: Any, num_faces: int | None = None, name: str = "N",
                named: tuple[str, ...] = NAMED) -> Level:
    """``N`` checked: an integer in [1, MAX_LEVEL], one such integer per face (shape
    ``(num_faces,)`` when given), or one of ``named``; a ValueError naming ``name`` and, per
    face, the first offending index otherwise."""
    if isinstance(N, str) and N in named:
        return N
    if isinstance(N, (list, tuple, np.ndarray)):
        a = check_int_array(name, N, 1, MAX_LEVEL, "level", (None,))
        if num_faces is not None and a.shape != (num_faces,):
            raise ValueError(f"{name}: per-face levels need shape ({num_faces},), got {a.shape}")
        return a
    return check_int(name, N, 1, MAX_LEVEL)


def resolve_level(N: Level, scene: Any, name: str = "N") -> np.ndarray:
    """A checked level (``check_level``) for ``scene``, as the contiguous (F,) int32 array
    the tracers take: ``"per-face"`` from ``scene.meta["N_per_face"]`` (checked like a
    user's array), ``"screen"`` from the scene's camera."""
    F = scene.num_faces
    if isinstance(N, str):
        if N == SCREEN:
            from ..datasets.screen import screen_levels

            return screen_levels(scene)
        if N != PER_FACE:
            raise ValueError(f"{name}: unknown level {N!r} (named levels: {', '.join(NAMED)})")
        if "N_per_face" not in scene.meta:
            raise ValueError(f"{name}={PER_FACE}: scene {scene.name!r} has no "
                             "meta['N_per_face']")
        N = check_level(scene.meta["N_per_face"], F, f"{name} (meta['N_per_face'])")
    return per_face_level(N, F, name)


def per_face_level(N: int | np.ndarray, num_faces: int, name: str = "N") -> np.ndarray:
    """A checked integer or per-face level as a contiguous (num_faces,) int32 array."""
    if isinstance(N, np.ndarray):
        if N.shape != (num_faces,):
            raise ValueError(f"{name}: per-face levels need shape ({num_faces},), got {N.shape}")
        return np.ascontiguousarray(N, np.int32)
    return np.full(num_faces, int(N), np.int32)


def level_label(N: Level) -> int | str:
    """How a level is named in a method's config and a results row: the integer, the named
    level, or ``"per-face"`` for an array."""
    return N if isinstance(N, (int, str)) else PER_FACE
