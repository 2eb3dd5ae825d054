"""The method registry: built-in methods by module path, plus the ``dispbench.methods``
entry-point group for external packages, plus ``register`` at run time."""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any

from .base import Method

# name -> "module:Class" inside this package. One line per built-in method.
BUILTIN: dict[str, str] = {
    "direct": ".direct:Direct",
    "pretess": ".pretess:Pretess",
    "march": ".march:March",
    "cache": ".cache:Cache",
}

ENTRY_POINT_GROUP = "dispbench.methods"

_registered: dict[str, type[Method]] = {}


def register(cls: type[Method]) -> type[Method]:
    """Register a Method subclass under ``cls.name`` (usable as a class decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise TypeError(f"register: {cls!r} is not a Method subclass")
    _registered[cls.name] = cls
    return cls


def unregister(name: str) -> None:
    """Remove a method registered at run time."""
    _registered.pop(name, None)


def _external() -> dict[str, Any]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def names() -> list[str]:
    """All method names: built-in, then entry points, then run-time registrations."""
    out = list(BUILTIN)
    for n in [*_external(), *_registered]:
        if n not in out:
            out.append(n)
    return out


def get(name: str) -> type[Method]:
    """The Method class registered as ``name``."""
    if name in _registered:
        return _registered[name]
    if name in BUILTIN:
        mod, _, cls = BUILTIN[name].partition(":")
        return getattr(importlib.import_module(mod, __package__), cls)
    ext = _external()
    if name in ext:
        cls = ext[name].load()
        if not (isinstance(cls, type) and issubclass(cls, Method)):
            raise TypeError(f"entry point {name!r} does not name a Method subclass")
        return cls
    raise ValueError(f"unknown method {name!r}; known: {', '.join(names())}")


def create(name: str, **params: Any) -> Method:
    """Instantiate the method ``name`` with ``params`` (validated by the method)."""
    return get(name)(**params)
