"""The ``embreesubdiv`` method folder (Embree 3 subdivision geometry with displacement)."""

from .method import EmbreeSubdiv

__all__ = ["EmbreeSubdiv"]
