"""The ``embreegrid`` method folder (native Embree 3 grid primitives)."""

from .method import EmbreeGrid

__all__ = ["EmbreeGrid"]
