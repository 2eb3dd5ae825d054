"""Helpers shared by the scene generators: camera framing, normals, metadata (from
``datasets/framing.py``, shared with the mesh reader) and the noise amplitude."""

from __future__ import annotations

from ..framing import frame_camera, light_above, numeric_reference, vertex_normals

__all__ = ["fbm_amplitude", "frame_camera", "light_above", "numeric_reference", "vertex_normals"]


def fbm_amplitude(bound: float, octaves: int, gain: float) -> float:
    """The noise amplitude whose proven bound (1.5 per octave, noise.hpp) is ``bound``."""
    return bound / (1.5 * sum(gain**o for o in range(octaves)))
