"""The method registry: built-in methods by module path, plus the ``dispbench.methods``
entry-point group for external packages, plus ``register`` at run time."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from .base import Method

# name -> "module:Class" inside this package. One line per built-in method.
BUILTIN: dict[str, str] = {
    "direct": ".direct:Direct",
    "pretess": ".pretess:Pretess",
    "march": ".march:March",
    "hier": ".hier:Hier",
    "hierstore": ".hierstore:HierStore",
    "cache": ".cache:Cache",
    "embree": ".embree:Embree",
    "embreegrid": ".embreegrid:EmbreeGrid",
    "embreesubdiv": ".embreesubdiv:EmbreeSubdiv",
}

ENTRY_POINT_GROUP = "dispbench.methods"


class MethodUnavailableError(RuntimeError):
    """A registered method that cannot run on this machine (an optional native library is
    missing); the message names what to install. A method class that may be unavailable sets
    the class attributes ``available = False`` and ``unavailable_reason``, and its constructor
    raises this error; the runner then records the run with status ``unavailable`` and the
    tests skip it."""


def unavailable_reason(name: str) -> str:
    """Why the method ``name`` cannot run here ("" if it can)."""
    cls = get(name)
    return "" if getattr(cls, "available", True) else str(getattr(cls, "unavailable_reason", ""))

_registered: dict[str, type[Method]] = {}
_plugins: set[str] = set()  # plugin modules imported by this process (load_plugins)


def register(cls: type[Method]) -> type[Method]:
    """Register a Method subclass under ``cls.name`` (usable as a class decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise TypeError(f"register: {cls!r} is not a Method subclass")
    _registered[cls.name] = cls
    return cls


def load_plugins(plugins: list[str]) -> None:
    """Import modules (dotted names or .py paths) that register extra methods; a plugin
    already imported by this process is not imported again (the CLI, the runner and each
    worker all ask for the same list)."""
    for p in plugins:
        key = str(Path(p).resolve()) if p.endswith(".py") else p
        if key in _plugins:
            continue
        if p.endswith(".py"):
            spec = importlib.util.spec_from_file_location(f"_dispbench_plugin_{len(_plugins)}", p)
            if spec is None or spec.loader is None:
                raise ValueError(f"plugin: cannot load {p!r}")
            mod = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = mod
            spec.loader.exec_module(mod)
        else:
            importlib.import_module(p)
        _plugins.add(key)


def unregister(name: str) -> None:
    """Remove a method registered at run time (ValueError for any other name)."""
    if name not in _registered:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(names())} "
                         f"(registered at run time: {', '.join(_registered) or 'none'})")
    del _registered[name]


def registered_at_run_time() -> list[str]:
    """Names registered by ``register`` in this process (no entry-point scan: cheap)."""
    return list(_registered)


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
