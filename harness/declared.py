"""What the registered methods declare for the harness (``Method``'s class attributes
``plot_style``, ``work_counters``, ``crossover_role``, ``references``, ``leak_benchmark`` and
``bytes_per_micro_triangle``), read through the registry, so that the tables, plots, leak
benchmark and units name no method and a plug-in appears in each of them by declaring (or
defaulting) the same attributes."""

from __future__ import annotations

from typing import Any

from ..methods import registry
from ..methods.base import Method

BASELINE, DISPLACED = "baseline", "displaced"
CROSSOVER_ROLES = (BASELINE, DISPLACED, None)


def method_class(name: str) -> type[Method] | None:
    """The registered class of ``name``, or None for a name the registry does not know (a
    row of a method no longer registered, or a variant label)."""
    if name not in registry.names():
        return None
    return registry.get(name)


def declared(name: str, attr: str, default: Any = None) -> Any:
    """Class attribute ``attr`` of method ``name`` (``default`` for an unknown name)."""
    cls = method_class(name)
    return default if cls is None else getattr(cls, attr, default)


def _with(pred: Any) -> list[str]:
    """Registered names (registry order) whose class satisfies ``pred``."""
    return [n for n in registry.names() if pred(registry.get(n))]


def baselines() -> list[str]:
    """Methods the crossover tables set the others against (``crossover_role`` "baseline"),
    in registry order: the first is the reference baseline of the agreement and claims
    tables."""
    return _with(lambda c: c.crossover_role == BASELINE)


def displaced_methods() -> list[str]:
    """Methods the crossover tables set against each baseline (``crossover_role``
    "displaced"), by name (the tables' row order)."""
    return sorted(_with(lambda c: c.crossover_role == DISPLACED))


def reference_pair() -> tuple[str, str]:
    """(displaced method, baseline) the agreement and claims tables compare: the first of
    each role in registry order (the registry lists the project's reference method first)."""
    d = _with(lambda c: c.crossover_role == DISPLACED)
    b = baselines()
    if not d or not b:
        raise ValueError("crossover_role: the tables need at least one registered method of "
                         f"each role {BASELINE!r} and {DISPLACED!r}; got displaced {d}, "
                         f"baseline {b}")
    return d[0], b[0]


def work_counters() -> dict[str, tuple[str, ...]]:
    """Method -> its ``work_counters`` (per-ray counters summed as "work per ray"), for every
    method declaring some, by name."""
    return {n: tuple(registry.get(n).work_counters) for n in sorted(
        _with(lambda c: bool(c.work_counters)))}


def with_references() -> list[str]:
    """Methods with a comparison table of their own (non-empty ``references``), in registry
    order."""
    return _with(lambda c: bool(c.references))


def leak_methods() -> list[str]:
    """Methods ``dispbench leaks`` traces by default (``leak_benchmark``), registry order."""
    return _with(lambda c: bool(c.leak_benchmark))


def memory_model() -> tuple[str, float]:
    """(method, bytes per stored micro-triangle) of the first registered method declaring
    ``bytes_per_micro_triangle``: the stored-triangle cost the tables and plots quote."""
    for n in _with(lambda c: c.bytes_per_micro_triangle is not None):
        return n, float(registry.get(n).bytes_per_micro_triangle)  # type: ignore[arg-type]
    raise ValueError("bytes_per_micro_triangle: no registered method declares a memory model "
                     "of stored micro-triangles")
