"""The ``cache`` method folder."""

from .method import Cache

__all__ = ["Cache"]
