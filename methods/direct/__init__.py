"""The ``direct`` method folder."""

from .method import Direct

__all__ = ["Direct"]
