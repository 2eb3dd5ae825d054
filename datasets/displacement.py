"""Displacement specs: plain dicts with a "type" key, validated and compiled for the C++ core.

A spec is data, never a Python callback, so that every method evaluates it with the same C++
evaluator (``datasets/core/include/dispbench/displacement.hpp``). ``compile_spec`` flattens a
spec tree into the arrays the evaluators read. To add a type: docs/adding_a_displacement.md
(C++ eval and bound, the ``DispKind`` enumerator and ``kTypes`` row, ``param_count`` in
checks.hpp, and one entry in ``SPEC_TYPES`` below).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _displacement
from .images import is_image_path, load_height_image
from .validation import check_number


def _number(path: str, v: Any, positive: bool = False) -> float:
    return check_number(path, v, positive=positive)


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
    # Values filled in for fields the spec leaves out (part of the normalized spec and key).
    defaults: Mapping[str, Any] = field(default_factory=dict)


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


def _integer(path: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        if not (isinstance(v, (float, np.floating)) and math.isfinite(v) and v == int(v)):
            raise ValueError(f"{path}: must be an integer, got {v!r}")
    if not lo <= int(v) <= hi:
        raise ValueError(f"{path}: must be in [{lo}, {hi}], got {v!r}")
    return int(v)


def _flag(path: str, v: Any) -> bool:
    if not isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{path}: must be true or false, got {v!r}")
    return bool(v)


_MASK64 = (1 << 64) - 1


def _splitmix64(state: int) -> tuple[int, int]:
    """One step of splitmix64 (Steele, Lea, Flood 2014): (new state, output), exact integers."""
    state = (state + 0x9E3779B97F4A7C15) & _MASK64
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return state, z ^ (z >> 31)


def noise_permutation(seed: int) -> list[int]:
    """The 256-entry permutation of the noise lattice for ``seed``: Fisher-Yates driven by
    splitmix64, in Python integers, so that it is identical on every platform."""
    perm = list(range(256))
    state = seed & _MASK64
    for i in range(255, 0, -1):
        state, r = _splitmix64(state)
        j = r % (i + 1)
        perm[i], perm[j] = perm[j], perm[i]
    return perm


_NOISE_DEFAULTS: dict[str, Any] = {
    "octaves": 4, "lacunarity": 2.0, "gain": 0.5, "seed": 0, "turbulence": False,
}


def _noise(path: str, s: Mapping[str, Any]) -> list[float]:
    amp = _number(f"{path}.amplitude", required(path, s, "amplitude"))
    freq = _number(f"{path}.frequency", required(path, s, "frequency"), positive=True)
    octaves = _integer(f"{path}.octaves", s.get("octaves", 4), 1, 24)
    lac = _number(f"{path}.lacunarity", s.get("lacunarity", 2.0), positive=True)
    gain = _number(f"{path}.gain", s.get("gain", 0.5))
    seed = _integer(f"{path}.seed", s.get("seed", 0), 0, 2**63 - 1)
    turb = _flag(f"{path}.turbulence", s.get("turbulence", False))
    return [amp, freq, float(octaves), lac, gain, float(turb),
            *map(float, noise_permutation(seed))]


_WRAP_MODES = {"repeat": 1.0, "clamp": 0.0}
_TEXTURE_DEFAULTS: dict[str, Any] = {
    "amplitude": 1.0, "offset": 0.0, "scale": [1.0, 1.0], "wrap": "repeat",
}


def texture_image(path: str, v: Any) -> np.ndarray:
    """A texture's height image as a C-contiguous float64 (H, W) array, or a ValueError."""
    try:
        kind = np.asarray(v).dtype.kind
    except (TypeError, ValueError):  # ragged: reported below
        kind = None
    if kind == "b":  # True/False would silently become 1.0/0.0
        raise ValueError(f"{path}: must be a real numeric image, got booleans")
    try:
        img = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{path}: not a numeric (H, W) image ({e})") from None
    if img.ndim != 2 or img.shape[0] < 1 or img.shape[1] < 1:
        raise ValueError(f"{path}: expected a 2-D (H, W) height image, got shape {img.shape}")
    bad = np.argwhere(~np.isfinite(img))
    if bad.size:
        r, c = (int(x) for x in bad[0])
        raise ValueError(f"{path}: texel [{r}, {c}] is {img[r, c]} (must be finite)")
    return np.ascontiguousarray(img)


def _texture(path: str, s: Mapping[str, Any]) -> list[float]:
    img = texture_image(f"{path}.image", required(path, s, "image"))
    amp = _number(f"{path}.amplitude", s.get("amplitude", 1.0))
    off = _number(f"{path}.offset", s.get("offset", 0.0))
    sc = s.get("scale", [1.0, 1.0])
    if isinstance(sc, (list, tuple, np.ndarray)):
        if len(sc) != 2:
            raise ValueError(f"{path}.scale: must be a number or [su, sv], got {sc!r}")
        su, sv = (_number(f"{path}.scale[{i}]", x, positive=True) for i, x in enumerate(sc))
    else:
        su = sv = _number(f"{path}.scale", sc, positive=True)
    wrap = s.get("wrap", "repeat")
    if wrap not in _WRAP_MODES:
        raise ValueError(f"{path}.wrap: must be one of {sorted(_WRAP_MODES)}, got {wrap!r}")
    H, W = img.shape
    return [float(H), float(W), _WRAP_MODES[wrap], su, sv, amp, off, *img.ravel().tolist()]


def _smooth(path: str, s: Mapping[str, Any]) -> list[float]:
    # Offsets of the mesh tables, filled in by link_mesh once the mesh is known.
    return [-1.0, -1.0, -1.0]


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
    "noise": SpecType(
        _noise,
        fields=("amplitude", "frequency", "octaves", "lacunarity", "gain", "seed", "turbulence"),
        defaults=_NOISE_DEFAULTS,
        doc="Perlin gradient-noise fBm (or turbulence: sum of |noise|) at the base point",
    ),
    "texture": SpecType(
        _texture,
        fields=("image", "amplitude", "offset", "scale", "wrap"),
        defaults=_TEXTURE_DEFAULTS,
        doc="offset + amplitude * bilinear height image over the per-vertex uv (needs uv)",
    ),
    "smooth": SpecType(
        _smooth,
        doc="the paper's smoothing displacement: Hermite edges, lofted, blended (G1 at edges)",
    ),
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
    spec = {**st.defaults, **spec}
    if t == "texture" and is_image_path(spec.get("image")):  # a file: keys see its texels
        spec["image"] = load_height_image(spec["image"], f"{path}.image")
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


def node_paths(program: Program) -> list[tuple[str, str]]:
    """(type, path) of every node of a compiled program, in node order."""
    out: list[tuple[str, str]] = []
    queue: list[tuple[dict[str, Any], str]] = [(program.spec, "displacement")]
    while queue:
        s, path = queue.pop(0)
        out.append((s["type"], path))
        st = SPEC_TYPES[s["type"]]
        for key in st.children:
            subs = s[key] if st.list_children else [s[key]]
            for i, c in enumerate(subs):
                queue.append((c, f"{path}.{key}[{i}]" if st.list_children else f"{path}.{key}"))
    return out


def link_mesh(
    program: Program, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray
) -> Program:
    """Append the mesh tables that ``smooth`` nodes read (positions, normals, faces) to the
    program's parameters and point those nodes at them; other programs are returned as is."""
    smooth = np.flatnonzero(program.kind == _KIND_IDS["smooth"])
    if smooth.size == 0:
        return program
    params = program.params.copy()
    base = len(params)
    tables = [np.asarray(vertices, np.float64).ravel(), np.asarray(normals, np.float64).ravel(),
              np.asarray(faces, np.float64).ravel()]
    offsets = np.cumsum([base] + [len(t) for t in tables[:-1]]).astype(np.float64)
    for node in smooth:
        params[program.param_off[node]:program.param_off[node] + 3] = offsets
    params = np.concatenate([params, *tables])
    return Program(program.kind, program.param_off, program.child_off, program.child_count,
                   program.children, params, program.spec)
