"""The ``hier`` method folder."""

from .method import Hier

__all__ = ["Hier"]
