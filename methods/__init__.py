"""The algorithm floor: the Method contract, Hits, the registry and one folder per method.

Imports ``dispbench.datasets`` for the Scene and Rays types only.
"""

from .base import BuildStats, Hits, Method
from .registry import MethodUnavailableError, create, get, names, register, unregister

__all__ = ["BuildStats", "Hits", "Method", "MethodUnavailableError", "create", "get", "names",
           "register", "unregister"]
