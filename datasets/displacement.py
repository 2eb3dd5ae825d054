"""Displacement specs: plain dicts with a "type" key, validated and compiled for the C++ core.

A spec is data, never a Python callback, so that every method evaluates it with the same C++
evaluator (``methods/core/include/dispbench/displacement.hpp``). ``compile_spec`` flattens a
spec tree into the arrays the evaluators read. To add a type: one C++ file with its eval and
bound, one row in ``kTypes``, and one entry in ``SPEC_TYPES`` below.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _displacement


def _number(path: str, v: Any, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ValueError(f"{path}: must be a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ValueError(f"{path}: must be finite, got {x}")
    if positive and x <= 0:
        raise ValueError(f"{path}: must be > 0, got {x}")
    return x


def _vec3(path: str, v: Any) -> list[float]:
    if not isinstance(v, (list, tuple, np.ndarray)) or len(v) != 3:
        raise ValueError(f"{path}: must be a list of 3 numbers, got {v!r}")
    return [_number(f"{path}[{i}]", x) for i, x in enumerate(v)]


@dataclass(frozen=True)
class SpecType:
    """How one displacement type is validated and laid out for the C++ evaluator."""

    # Validates the spec's own fields and returns its parameters, in the C++ order.
    params: Callable[[str, Mapping[str, Any]], list[float]]
    # The keys holding child specs: a list key ("terms") or a single key ("of").
    children: tuple[str, ...] = ()
    list_children: bool = False
    fields: tuple[str, ...] = ()
    doc: str = ""


def required(path: str, s: Mapping[str, Any], key: str) -> Any:
    """The value of a required spec field, or an error naming it."""
    if key not in s:
        _missing(path, key)
    return s[key]


def _missing(path: str, key: str) -> Any:
    raise ValueError(f"{path}.{key}: required field is missing")


def _constant(path: str, s: Mapping[str, Any]) -> list[float]:
    return [_number(f"{path}.value", required(path, s, "value"))]


def _sphere(path: str, s: Mapping[str, Any]) -> list[float]:
    r = _number(f"{path}.radius", required(path, s, "radius"), positive=True)
    return [r, *_vec3(f"{path}.center", s.get("center", [0.0, 0.0, 0.0]))]


def _scale(path: str, s: Mapping[str, Any]) -> list[float]:
    return [_number(f"{path}.factor", required(path, s, "factor"))]


SPEC_TYPES: dict[str, SpecType] = {
    "constant": SpecType(_constant, fields=("value",), doc="h = value everywhere"),
    "sphere": SpecType(
        _sphere,
        fields=("radius", "center"),
        doc="h along the interpolated normal that lands the point on a sphere",
    ),
    "sum": SpecType(lambda p, s: [], children=("terms",), list_children=True,
                    doc="sum of the terms' heights"),
    "scale": SpecType(_scale, children=("of",), fields=("factor",), doc="factor * of"),
}


@dataclass
class Program:
    """A spec tree flattened into the arrays the C++ evaluators read (node 0 is the root)."""

    kind: np.ndarray
    param_off: np.ndarray
    child_off: np.ndarray
    child_count: np.ndarray
    children: np.ndarray
    params: np.ndarray
    spec: dict[str, Any] = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        """The keyword arguments the C++ bindings take for a program."""
        return {
            "kind": self.kind,
            "param_off": self.param_off,
            "child_off": self.child_off,
            "child_count": self.child_count,
            "children": self.children,
            "params": self.params,
        }


_KIND_IDS = {name: i for i, name in enumerate(_displacement.type_names())}
_unbound = set(SPEC_TYPES) - set(_KIND_IDS)
if _unbound:  # pragma: no cover - a build/source mismatch
    raise ImportError(f"displacement types without a C++ evaluator: {sorted(_unbound)}")


def normalize_spec(spec: Mapping[str, Any], path: str = "displacement") -> dict[str, Any]:
    """Validate a spec and return it with defaults filled in; errors name the offending field."""
    if not isinstance(spec, Mapping):
        raise ValueError(f"{path}: must be a dict with a 'type' key, got {type(spec).__name__}")
    t = spec.get("type")
    if t not in SPEC_TYPES:
        raise ValueError(
            f"{path}.type: unknown displacement type {t!r}; known: {', '.join(sorted(SPEC_TYPES))}"
        )
    st = SPEC_TYPES[t]
    allowed = {"type", *st.fields, *st.children}
    extra = sorted(set(spec) - allowed)
    if extra:
        raise ValueError(f"{path}: unknown field(s) {extra} for type {t!r}")
    st.params(path, spec)  # validates
    out: dict[str, Any] = {k: spec[k] for k in spec if k not in st.children}
    for key in st.children:
        if key not in spec:
            _missing(path, key)
        if st.list_children:
            terms = spec[key]
            if not isinstance(terms, (list, tuple)) or len(terms) == 0:
                raise ValueError(f"{path}.{key}: must be a non-empty list of specs")
            out[key] = [normalize_spec(c, f"{path}.{key}[{i}]") for i, c in enumerate(terms)]
        else:
            out[key] = normalize_spec(spec[key], f"{path}.{key}")
    if t == "sphere":
        out.setdefault("center", [0.0, 0.0, 0.0])
    return _plain(out)


def _plain(x: Any) -> Any:
    """Numpy scalars and arrays to plain JSON types, so that keys hash stably."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def spec_json(spec: Mapping[str, Any]) -> str:
    """Canonical JSON of a normalized spec (sorted keys): the part of a scene key it sets."""
    return json.dumps(spec, sort_keys=True, separators=(",", ":"))


def compile_spec(spec: Mapping[str, Any]) -> Program:
    """Validate ``spec`` and flatten it into a ``Program`` (breadth-first, root first)."""
    norm = normalize_spec(spec)
    nodes: list[tuple[str, dict[str, Any]]] = []
    params: list[float] = []
    kind: list[int] = []
    param_off: list[int] = []
    child_lists: list[list[int]] = []
    queue: list[tuple[dict[str, Any], str]] = [(norm, "displacement")]
    while queue:
        s, path = queue.pop(0)
        st = SPEC_TYPES[s["type"]]
        idx = len(nodes)
        nodes.append((path, s))
        kind.append(_KIND_IDS[s["type"]])
        param_off.append(len(params))
        params.extend(st.params(path, s))
        kids: list[int] = []
        for key in st.children:
            subs = s[key] if st.list_children else [s[key]]
            for i, c in enumerate(subs):
                kids.append(len(nodes) + len(queue))
                queue.append((c, f"{path}.{key}[{i}]" if st.list_children else f"{path}.{key}"))
        child_lists.append(kids)
        assert idx == len(child_lists) - 1
    child_off, children = [], []
    for kids in child_lists:
        child_off.append(len(children))
        children.extend(kids)
    i32 = np.int32
    return Program(
        kind=np.asarray(kind, i32),
        param_off=np.asarray(param_off, i32),
        child_off=np.asarray(child_off, i32),
        child_count=np.asarray([len(k) for k in child_lists], i32),
        children=np.asarray(children if children else [0], i32),
        params=np.asarray(params if params else [0.0], np.float64),
        spec=norm,
    )
