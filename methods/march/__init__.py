"""The ``march`` method folder."""

from .method import March

__all__ = ["March"]
