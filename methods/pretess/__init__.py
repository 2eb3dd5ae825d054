"""The ``pretess`` method folder."""

from .method import Pretess, PretessMemoryError

__all__ = ["Pretess", "PretessMemoryError"]
