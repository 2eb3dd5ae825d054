"""The ``embree`` method folder (native Embree 3 triangles), and the native Embree part the
``embreegrid`` and ``embreesubdiv`` folders share (``native.py``, ``embree_device.hpp``,
``embree_binding.hpp``)."""

from .method import Embree
from .native import EmbreeMemoryError

__all__ = ["Embree", "EmbreeMemoryError"]
