"""The ``hierstore`` method folder."""

from .method import HierStore

__all__ = ["HierStore"]
