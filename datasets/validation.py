"""The one input-checking layer of dispbench: Scene, Rays, displacement specs, per-face levels
and method parameters all validate through these functions, so every refusal is a
``ValueError`` that names the field and, for arrays, the first offending index
(``directions[17] is not finite``).

Limits, and why they exist:

- Coordinates (vertices, ray origins) and t bounds are refused above ``MAX_COORD`` = 1e100 in
  magnitude: the kernels form products of up to three coordinates (cross products, the
  march's cubic), which stay finite below 1e100 and overflow to inf/NaN above ~1e102.
- Ray directions must have a largest component in [``MIN_DIR``, ``MAX_DIR``] =
  [1e-100, 1e100]: |d|^2 underflows to 0 below ~1e-162 and 1 / |d| overflows, so a "tiny"
  direction silently becomes a degenerate one; t is measured in the direction's units.
- Levels (N) are integers in [1, ``MAX_LEVEL``] = [1, 32767]: the kernels hold level
  arithmetic in int32, the largest product being the conforming-edge rounding
  2 * i * N_edge + N of grid.hpp, which must stay below 2^31 (2 * 32767^2 < 2^31).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._displacement import MAX_LEVEL as _MAX_LEVEL

MAX_COORD = 1e100
MIN_DIR = 1e-100
MAX_DIR = 1e100
# Largest level whose int32 level arithmetic cannot overflow (2 N^2 < 2^31, see above): the
# C++ guard's constant (check::kMaxLevel), exported by the binding, never retyped.
MAX_LEVEL: int = int(_MAX_LEVEL)
INT32_MAX = 2**31 - 1
_REAL_KINDS = "iuf"


def _kind_error(name: str, arr: np.ndarray) -> str | None:
    k = arr.dtype.kind
    if k in _REAL_KINDS:
        return None
    what = {"c": "complex numbers (pass the real part explicitly)", "b": "booleans",
            "U": "strings", "S": "byte strings", "O": "Python objects (dtype object)",
            "M": "datetimes", "m": "timedeltas", "V": "structured records"}.get(k, str(arr.dtype))
    return f"{name}: must be a real numeric array, got {what}"


def as_real_array(name: str, a: Any) -> np.ndarray:
    """``a`` as a numpy array of a real numeric dtype: None, booleans, complex numbers,
    strings (even numeric ones) and object arrays are refused with a ValueError."""
    if a is None:
        raise ValueError(f"{name}: required, got None")
    try:
        arr = np.asarray(a)
    except (TypeError, ValueError) as e:  # ragged nested lists and the like
        raise ValueError(f"{name}: not a numeric array ({' '.join(str(e).split())})") from None
    msg = _kind_error(name, arr)
    if msg is not None:
        raise ValueError(msg)
    return arr


def check_shape(name: str, a: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """Return ``a`` as a C-contiguous float64 array of ``shape`` (None: any length)."""
    arr = as_real_array(name, a)
    want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
    if arr.ndim != len(shape) or any(
        s is not None and s != d for s, d in zip(shape, arr.shape, strict=True)
    ):
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.float64)


def first_bad(mask: np.ndarray) -> int | None:
    """The first (row) index where ``mask`` is true along its first axis, or None."""
    if mask.size == 0:
        return None
    rows = mask.reshape(len(mask), -1).any(axis=1) if mask.ndim > 1 else mask
    idx = np.flatnonzero(rows)
    return int(idx[0]) if idx.size else None


def check_finite(name: str, a: np.ndarray) -> np.ndarray:
    """Raise naming the first row of ``a`` that holds NaN or inf."""
    row = first_bad(~np.isfinite(a))
    if row is not None:
        raise ValueError(f"{name}[{row}] is not finite: {np.asarray(a[row]).tolist()}")
    return a


def check_magnitude(name: str, a: np.ndarray, limit: float = MAX_COORD) -> np.ndarray:
    """Raise naming the first row of ``a`` with a component above ``limit`` in magnitude."""
    row = first_bad(np.abs(a) > limit)
    if row is not None:
        raise ValueError(
            f"{name}[{row}] = {np.asarray(a[row]).tolist()} exceeds {limit:g} in magnitude "
            "(products of such coordinates overflow double); rescale the scene"
        )
    return a


def check_points(name: str, a: Any, rows: int | None = None, cols: int = 3) -> np.ndarray:
    # (the magnitude check follows the finiteness check, so NaN is reported as such)
    """A finite (rows, cols) float64 array with coordinates at most ``MAX_COORD``."""
    arr = check_finite(name, check_shape(name, a, (rows, cols)))
    return check_magnitude(name, arr)


def check_directions(name: str, d: np.ndarray) -> np.ndarray:
    """Directions must be non-zero with a largest component in [MIN_DIR, MAX_DIR]."""
    m = np.abs(d).max(axis=1) if len(d) else np.zeros(0)
    row = first_bad(m == 0)
    if row is not None:
        raise ValueError(f"{name}[{row}] has zero length")
    row = first_bad((m < MIN_DIR) | (m > MAX_DIR))
    if row is not None:
        raise ValueError(
            f"{name}[{row}] = {d[row].tolist()}: its length is outside [{MIN_DIR:g}, "
            f"{MAX_DIR:g}], where |d|^2 under- or overflows; rescale it (t is measured in "
            "the direction's units)"
        )
    return d


def check_per_ray(name: str, v: Any, n: int, default: float) -> np.ndarray:
    """A per-ray (n,) float64 bound: None -> ``default``, a scalar broadcast, or n values;
    NaN and magnitudes above MAX_COORD (other than +-inf) are refused."""
    if v is None:
        return np.full(n, default)
    a = as_real_array(name, v).astype(np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    elif a.shape != (n,):
        raise ValueError(f"{name}: expected a scalar or shape ({n},) (one per ray), got {a.shape}")
    row = first_bad(np.isnan(a))
    if row is not None:
        raise ValueError(f"{name}[{row}] is NaN")
    row = first_bad(np.isfinite(a) & (np.abs(a) > MAX_COORD))
    if row is not None:
        raise ValueError(f"{name}[{row}] = {a[row]:g} exceeds {MAX_COORD:g} in magnitude "
                         "(use inf for an unbounded ray)")
    return np.ascontiguousarray(a)


def check_int(name: str, v: Any, lo: int, hi: int) -> int:
    """A scalar integer in [lo, hi] (Python or numpy integers; not bool, float or str)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        if isinstance(v, (float, np.floating)) and float(v).is_integer():
            raise ValueError(f"{name}: must be an integer in [{lo}, {hi}], got the float {v!r}")
        raise ValueError(f"{name}: must be an integer in [{lo}, {hi}], got {v!r}")
    if not lo <= int(v) <= hi:
        raise ValueError(f"{name}: must be an integer in [{lo}, {hi}], got {int(v)}")
    return int(v)


def check_number(name: str, v: Any, positive: bool = False, limit: float | None = None) -> float:
    """A finite real scalar (> 0 if ``positive``; |v| <= ``limit`` if given)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name}: must be a number, got {v!r}")
    try:
        x = float(v)
    except OverflowError:
        raise ValueError(f"{name}: {v!r} overflows double") from None
    if not math.isfinite(x):
        raise ValueError(f"{name}: must be finite, got {x}")
    if positive and x <= 0:
        raise ValueError(f"{name}: must be > 0, got {x}")
    if limit is not None and abs(x) > limit:
        raise ValueError(f"{name}: {x:g} exceeds {limit:g} in magnitude")
    return x


def check_int_array(name: str, a: Any, lo: int, hi: int, what: str = "value",
                    shape: tuple[int | None, ...] | None = None) -> np.ndarray:
    """An integer array (integer-valued floats accepted) with every entry in [lo, hi], as
    int32; the error names the first offending index: ``N[5] = 4294967299 exceeds 46340``."""
    arr = as_real_array(name, a)
    if shape is not None and (arr.ndim != len(shape) or any(
            s is not None and s != d for s, d in zip(shape, arr.shape, strict=True))):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    flat = arr.reshape(-1)
    if arr.dtype.kind == "f":
        bad = ~np.isfinite(flat) | (flat != np.round(flat))
        i = first_bad(bad)
        if i is not None:
            raise ValueError(
                f"{name}{_index(arr, i)} = {flat[i].item()!r} is not an integer {what}")
    # Compare in the array's own type (int64/uint64/float): no wraparound before the check.
    low, high = flat < lo, flat > hi
    i = first_bad(low | high)
    if i is not None:
        v = flat[i].item()
        if high[i]:
            raise ValueError(f"{name}{_index(arr, i)} = {v} exceeds the largest {what} {hi}")
        raise ValueError(f"{name}{_index(arr, i)} = {v} is below the smallest {what} {lo}")
    return np.ascontiguousarray(arr, dtype=np.int32)


def _index(arr: np.ndarray, flat_index: int) -> str:
    idx = np.unravel_index(flat_index, arr.shape) if arr.ndim else ()
    return "".join(f"[{int(i)}]" for i in idx)


# -- named parameters (scenes, ray sets, CLI options, suite fields) ---------------------------
# Each generator declares how its keyword parameters are checked (``checked_params``); the
# same declaration checks them when a suite is read (``check_params``), before anything runs.

@dataclass(frozen=True)
class Int:
    """An integer parameter in [lo, hi] (not a bool, a float or a string)."""

    lo: int
    hi: int

    def __call__(self, name: str, v: Any) -> int:
        return check_int(name, v, self.lo, self.hi)

    def describe(self) -> str:
        hi = "2^63 - 1" if self.hi == 2**63 - 1 else str(self.hi)
        return f"integer in [{self.lo}, {hi}]"


@dataclass(frozen=True)
class Real:
    """A finite real parameter in the interval (lo, hi), each end open or closed (None: no
    bound)."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    why: str = ""

    def __call__(self, name: str, v: Any) -> float:
        x = check_number(name, v)
        below = self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo)
        above = self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi)
        if below or above:
            why = f" ({self.why})" if self.why else ""
            raise ValueError(f"{name}: must be a number in {self.describe_range()}{why}, "
                             f"got {x:g}")
        return x

    def describe_range(self) -> str:
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{'(' if self.lo_open or self.lo is None else '['}{lo}, {hi}" \
               f"{')' if self.hi_open or self.hi is None else ']'}"

    def describe(self) -> str:
        return f"number in {self.describe_range()}"


POSITIVE = Real(0.0, MAX_COORD, lo_open=True)


@dataclass(frozen=True)
class Bool:
    """A true/false parameter (only bools: 1, "yes" and "true" are refused)."""

    def __call__(self, name: str, v: Any) -> bool:
        if not isinstance(v, (bool, np.bool_)):
            raise ValueError(f"{name}: must be true or false, got {v!r}")
        return bool(v)

    def describe(self) -> str:
        return "true or false"


@dataclass(frozen=True)
class Choice:
    """One of a few strings."""

    options: tuple[str, ...]

    def __call__(self, name: str, v: Any) -> str:
        if not isinstance(v, str) or v not in self.options:
            raise ValueError(f"{name}: must be one of {', '.join(self.options)}, got {v!r}")
        return v

    def describe(self) -> str:
        return "one of " + ", ".join(self.options)


@dataclass(frozen=True)
class FilePath:
    """A non-empty file path (a str or path-like); whether it exists is the reader's check."""

    def __call__(self, name: str, v: Any) -> str:
        import os

        if not isinstance(v, (str, os.PathLike)) or not str(v).strip():
            raise ValueError(f"{name}: must be a non-empty file path, got {v!r}")
        return str(v)

    def describe(self) -> str:
        return "file path"


@dataclass(frozen=True)
class Point:
    """A finite (x, y, z) point, each coordinate at most MAX_COORD in magnitude."""

    def __call__(self, name: str, v: Any) -> list[float]:
        if isinstance(v, (str, bytes)):
            raise ValueError(f"{name}: expected three coordinates (x, y, z), got {v!r}")
        a = as_real_array(name, v)
        if a.shape != (3,):
            raise ValueError(f"{name}: expected three coordinates (x, y, z), got {v!r}")
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: {a.tolist()} is not finite")
        if np.abs(a).max() > MAX_COORD:
            raise ValueError(f"{name}: {a.tolist()} exceeds {MAX_COORD:g} in magnitude")
        return a.tolist()

    def describe(self) -> str:
        return "point [x, y, z]"


@dataclass(frozen=True)
class Table:
    """A dict (checked further by whoever reads it, e.g. a displacement spec)."""

    def __call__(self, name: str, v: Any) -> Any:
        from collections.abc import Mapping

        if not isinstance(v, Mapping):
            raise ValueError(f"{name}: must be a table (dict), got {v!r}")
        return v

    def describe(self) -> str:
        return "table"


@dataclass(frozen=True)
class OrNone:
    """``inner``, or None (the parameter's default behaviour)."""

    inner: Any

    def __call__(self, name: str, v: Any) -> Any:
        return None if v is None else self.inner(name, v)

    def describe(self) -> str:
        return f"{self.inner.describe()} or none"


# A seed of numpy's generators and of the noise lattice (non-negative, 63 bits).
SEED = Int(0, 2**63 - 1)


def check_params(where: str, fn: Any, params: Any, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """``params`` (keyword parameters of ``fn``) checked against ``fn.param_spec`` (set by
    ``checked_params``): an unknown name lists the known ones, a bad value names the
    parameter and the value (``scene 'icosphere': radius: must be a number, got '2'``).
    Returns the checked values; names in ``skip`` are passed through unchecked."""
    from collections.abc import Mapping

    if not isinstance(params, Mapping):
        raise ValueError(f"{where}: parameters must be a table (dict), got {params!r}")
    spec = getattr(fn, "param_spec", {})
    bad = sorted(str(k) for k in params if k not in spec and k not in skip)
    if bad:
        known = ", ".join(spec) or "none"
        raise ValueError(f"{where}: unknown parameter(s) {bad}; known: {known}")
    return {k: v if k in skip else spec[k](f"{where}: {k}", v) for k, v in params.items()}


def checked_params(where: str, **spec: Any) -> Any:
    """Decorator: check a generator's keyword parameters with ``spec`` (name -> checker,
    e.g. ``radius=POSITIVE``) on every call; an unknown keyword lists the known ones.
    Positional parameters not in ``spec`` (a scene, points, normals) pass through. The
    checkers stay on the function as ``param_spec`` for ``check_params``."""
    import functools
    import inspect

    def wrap(fn: Any) -> Any:
        sig = inspect.signature(fn)
        missing = set(spec) - set(sig.parameters)
        if missing:
            raise TypeError(f"{fn.__name__}: spec names no parameter {sorted(missing)}")

        @functools.wraps(fn)
        def call(*args: Any, **kwargs: Any) -> Any:
            try:
                bound = sig.bind(*args, **kwargs)
            except TypeError as e:
                unknown = sorted(set(kwargs) - set(sig.parameters))
                if unknown:
                    raise ValueError(f"{where}: unknown parameter(s) {unknown}; known: "
                                     f"{', '.join(spec)}") from None
                raise ValueError(f"{where}: {e}") from None
            for k in list(bound.arguments):
                if k in spec:
                    bound.arguments[k] = spec[k](f"{where}: {k}", bound.arguments[k])
            return fn(*bound.args, **bound.kwargs)

        call.param_spec = dict(spec)  # type: ignore[attr-defined]
        return call

    return wrap
