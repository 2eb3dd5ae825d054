"""What the registered methods declare for the harness (``Method``'s class attributes
``plot_style``, ``work_counters``, ``crossover_role``, ``references``, ``leak_benchmark`` and
``bytes_per_micro_triangle``), read through the registry, so that the tables, plots, leak
benchmark and units name no method and a plug-in appears in each of them by declaring (or
defaulting) the same attributes."""

from __future__ import annotations

import sys
from importlib.metadata import entry_points
from typing import Any

from ..methods import registry
from ..methods.base import Method

BASELINE, DISPLACED = "baseline", "displaced"
CROSSOVER_ROLES = (BASELINE, DISPLACED, None)


# Entry-point names by sys.path: scanning the installed distributions costs ~20 ms, and the
# plots ask for a style per series and per label (a test's conftest puts its plug-in's
# distribution on sys.path, which makes a new key).
_ENTRY_POINTS: dict[tuple[str, ...], frozenset[str]] = {}


def _entry_point_names() -> frozenset[str]:
    key = tuple(sys.path)
    if key not in _ENTRY_POINTS:
        _ENTRY_POINTS[key] = frozenset(
            ep.name for ep in entry_points(group=registry.ENTRY_POINT_GROUP))
    return _ENTRY_POINTS[key]


def method_class(name: str) -> type[Method] | None:
    """The registered class of ``name``, or None for a name the registry does not know (a
    row of a method no longer registered, or a variant label)."""
    if name in registry.BUILTIN or name in registry.registered_at_run_time() or \
            name in _entry_point_names():
        return registry.get(name)
    return None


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


# matplotlib keyword arguments a ``plot_style`` may hold.
STYLE_KEYS = frozenset({"color", "marker", "ms", "lw", "ls", "alpha", "zorder"})


def check_declared(cls: type[Method]) -> None:
    """Refuse (ValueError naming the class, the attribute and the value) a method class whose
    declarations for the harness are not valid: the style keys and values matplotlib takes,
    work counters among its counters (``counter_names`` where it names them), a known
    crossover role, registered references other than itself holding a displaced method and
    a baseline, a bool ``leak_benchmark`` and a positive finite memory model or None."""
    import math

    from matplotlib.colors import is_color_like
    from matplotlib.lines import Line2D
    from matplotlib.markers import MarkerStyle

    who = getattr(cls, "name", cls.__name__)

    def bad(attr: str, why: str) -> ValueError:
        return ValueError(f"{who}.{attr}: {why}, got {getattr(cls, attr)!r}")

    st = cls.plot_style
    if not isinstance(st, dict) or not set(st) <= STYLE_KEYS:
        raise bad("plot_style", f"a dict with keys among {sorted(STYLE_KEYS)}")
    if "color" in st and not is_color_like(st["color"]):
        raise bad("plot_style", "color: not a matplotlib colour")
    if "marker" in st:
        try:
            MarkerStyle(st["marker"])
        except ValueError:
            raise bad("plot_style", "marker: not a matplotlib marker") from None
    for k in ("ms", "lw", "alpha", "zorder"):
        v = st.get(k, 1.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0 or (k == "alpha" and v > 1):
            raise bad("plot_style", f"{k}: a finite number >= 0 (alpha at most 1)")
    if "ls" in st:
        try:
            Line2D([], [], ls=st["ls"])
        except ValueError:
            raise bad("plot_style", "ls: not a matplotlib line style") from None
    wc = cls.work_counters
    if not isinstance(wc, tuple) or not all(isinstance(c, str) and c for c in wc):
        raise bad("work_counters", "a tuple of counter names")
    known = getattr(cls, "counter_names", None)
    if known is not None and not set(wc) <= set(known):
        raise bad("work_counters", f"names among its counter_names {tuple(known)}")
    if cls.crossover_role not in CROSSOVER_ROLES:
        raise bad("crossover_role", f"one of {CROSSOVER_ROLES}")
    refs = cls.references
    if not isinstance(refs, tuple) or who in refs or \
            any(r not in registry.names() for r in refs):
        raise bad("references", "a tuple of other registered method names")
    roles = {getattr(registry.get(r), "crossover_role", None) for r in refs}
    if refs and not {BASELINE, DISPLACED} <= roles:
        raise bad("references", "one displaced method and one baseline among them")
    if not isinstance(cls.leak_benchmark, bool):
        raise bad("leak_benchmark", "True or False")
    b = cls.bytes_per_micro_triangle
    if b is not None and (isinstance(b, bool) or not isinstance(b, (int, float))
                          or not math.isfinite(b) or b <= 0):
        raise bad("bytes_per_micro_triangle", "a positive finite number of bytes, or None")
