"""A testing kit for methods, installed as ``dispbench.testing``: ``check_method`` runs the
Method contract, agreement with ``direct`` and the bad-input checks on any method, built-in or
plugged in, with no test edits (as scikit-learn's ``check_estimator`` does for estimators).

What a method is checked with comes from its class attributes (documented in
``methods/base.py``): ``smoke_params`` (a small instance it accepts), ``bad_params``
(parameter sets its constructor must reject) and ``direct_agreement`` (how closely its hits
follow ``direct``'s). The checks never name a method.

    from dispbench.testing import check_method
    check_method("direct")              # or a Method subclass, or check_method("march", N=8)
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from ..datasets import Rays, Scene, make_scene
from ..methods import registry
from ..methods.base import BuildStats, Hits, Method
from . import metrics

# The kit's scene and rays: the 20-face icosphere, and seeded rays from a sphere of radius
# 2.5 towards points near the centre, so that the set holds both hits and misses.
KIT_SCENE = "icosphere"
KIT_RAYS = 600
KIT_SEED = 11


class MethodCheckError(AssertionError):
    """A method failed one of the kit's checks (the message names the method and check)."""


def kit_scene() -> Scene:
    """The scene every check traces (cached by the scene generator)."""
    return make_scene(KIT_SCENE)


def kit_rays(n: int = KIT_RAYS, seed: int = KIT_SEED) -> Rays:
    """Seeded rays from a sphere of radius 2.5 towards random points near the origin."""
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o = 2.5 * o / np.linalg.norm(o, axis=1, keepdims=True)
    d = rng.normal(size=(n, 3)) * 0.7 - o
    return Rays.make(o, d)


def resolve(name_or_class: str | type[Method]) -> type[Method]:
    """The Method class for a registry name, or the class itself."""
    if isinstance(name_or_class, str):
        return registry.get(name_or_class)
    if isinstance(name_or_class, type) and issubclass(name_or_class, Method):
        return name_or_class
    raise TypeError(f"check_method: expected a method name or a Method subclass, "
                    f"got {name_or_class!r}")


class _Context:
    """One method under test: its class, its parameters, the kit's scene and rays."""

    def __init__(self, cls: type[Method], params: dict[str, Any]) -> None:
        if not getattr(cls, "available", True):
            # Not a failure of the method: its optional library is missing here.
            raise registry.MethodUnavailableError(
                f"{getattr(cls, 'name', cls.__name__)}: unavailable: "
                f"{getattr(cls, 'unavailable_reason', '')}")
        self.cls = cls
        self.params = {**dict(getattr(cls, "smoke_params", {})), **params}
        self.params.pop("threads", None)  # each check sets its own thread count
        self.scene = kit_scene()
        self.rays = kit_rays()

    def make(self, threads: int = 1, **over: Any) -> Method:
        return self.cls(**{**self.params, **over, "threads": threads})

    def fail(self, check: str, why: str) -> MethodCheckError:
        return MethodCheckError(f"{self.cls.__name__} ({getattr(self.cls, 'name', '?')}), "
                                f"check {check!r}, params {self.params}: {why}")

    def expect(self, ok: Any, check: str, why: str) -> None:
        if not ok:
            raise self.fail(check, why)

    def raises(self, kind: type[Exception], match: str, what: str,
               fn: Callable[[], Any]) -> None:
        """``fn()`` must raise ``kind`` with ``match`` in its message (no pytest needed)."""
        try:
            fn()
        except kind as e:
            if match not in str(e):
                raise self.fail("bad_input", f"{what}: {kind.__name__} {str(e)!r} does not "
                                f"name {match!r}") from e
            return
        except Exception as e:  # noqa: BLE001 - any other error is the failure reported
            raise self.fail("bad_input", f"{what}: expected {kind.__name__}, got "
                            f"{type(e).__name__}: {e}") from e
        raise self.fail("bad_input", f"{what}: expected {kind.__name__}, nothing was raised")


def check_attributes(c: _Context) -> None:
    """name, knob, description and params are set; smoke_params names known parameters."""
    cls = c.cls
    for attr, kind in (("name", str), ("knob", str), ("description", str), ("params", dict)):
        v = getattr(cls, attr, None)
        c.expect(isinstance(v, kind) and v, "attributes", f"{attr} must be a non-empty {kind}")
    c.expect("threads" in cls.params, "attributes", "params must document 'threads'")
    unknown = set(c.params) - set(cls.params)
    c.expect(not unknown, "attributes", f"smoke_params names undocumented parameters "
             f"{sorted(unknown)}; documented: {sorted(cls.params)}")
    for bad in getattr(cls, "bad_params", ()):
        c.expect(isinstance(bad, dict), "attributes", f"bad_params entries must be dicts, "
                 f"got {bad!r}")


def check_hits_contract(c: _Context) -> None:
    """prepare returns BuildStats; trace returns Hits of the contract's shapes and dtypes,
    misses encoded as t = +inf and prim = -1, hits inside [t_min, t_max], on a valid face,
    with a unit normal and base barycentrics inside the triangle; memory_bytes > 0."""
    m = c.make(1)
    stats = m.prepare(c.scene)
    c.expect(isinstance(stats, BuildStats) and stats.build_s >= 0, "hits_contract",
             f"prepare must return BuildStats with build_s >= 0, got {stats!r}")
    h = m.trace(c.rays)
    n = len(c.rays)
    c.expect(isinstance(h, Hits), "hits_contract", f"trace must return Hits, got {type(h)}")
    for field, shape, dtype in (("t", (n,), np.float64), ("prim", (n,), np.int32),
                                ("bary", (n, 2), np.float64), ("normal", (n, 3), np.float64)):
        a = getattr(h, field)
        c.expect(a.shape == shape and a.dtype == dtype, "hits_contract",
                 f"Hits.{field}: expected {shape} {np.dtype(dtype)}, got {a.shape} {a.dtype}")
    miss = h.prim < 0
    c.expect(0 < miss.sum() < n, "hits_contract",
             f"{int((~miss).sum())} of {n} kit rays hit; the set holds both hits and misses")
    c.expect(np.all(np.isinf(h.t[miss])) and np.all(h.prim[miss] == -1), "hits_contract",
             "a miss must have t = +inf and prim = -1")
    hit = ~miss
    c.expect(np.all(np.isfinite(h.t[hit])), "hits_contract", "a hit must have a finite t")
    c.expect(np.all(h.prim[hit] < c.scene.num_faces), "hits_contract",
             "prim must index a base triangle")
    c.expect(np.all((h.t[hit] >= c.rays.t_min[hit]) & (h.t[hit] <= c.rays.t_max[hit])),
             "hits_contract", "a hit's t must lie in [t_min, t_max]")
    lengths = np.linalg.norm(h.normal[hit], axis=1)
    c.expect(np.allclose(lengths, 1.0, atol=1e-5), "hits_contract",
             f"hit normals must be unit (worst length {lengths[np.argmax(abs(lengths - 1))]})")
    b = h.bary[hit]
    c.expect(np.all(b >= -1e-6) and np.all(b.sum(axis=1) <= 1 + 1e-6), "hits_contract",
             "base barycentrics (b, c) must lie inside the triangle")
    for key, v in h.counters.items():
        c.expect(np.shape(v) == (n,), "hits_contract", f"counter {key!r}: expected ({n},)")
    mem = m.memory_bytes()
    c.expect(isinstance(mem, int) and mem > 0, "hits_contract",
             f"memory_bytes() must be an int > 0, got {mem!r}")
    empty = m.trace(np.zeros((0, 3)), np.zeros((0, 3)))
    c.expect(len(empty) == 0 and empty.prim.dtype == np.int32, "hits_contract",
             "an empty ray set must give empty Hits")


def check_deterministic(c: _Context) -> None:
    """Two runs at 2 threads and one at 1 thread give bit-identical hits."""
    runs = []
    for threads in (1, 2, 2):
        m = c.make(threads)
        m.prepare(c.scene)
        runs.append(m.trace(c.rays))
    for other in runs[1:]:
        for field in ("prim", "t", "bary", "normal"):
            c.expect(np.array_equal(getattr(runs[0], field), getattr(other, field)),
                     "deterministic", f"Hits.{field} differs between runs or thread counts")


def check_t_range(c: _Context) -> None:
    """A hit beyond t_max is not reported, and t_min cuts the hits before it."""
    m = c.make(1)
    m.prepare(c.scene)
    full = m.trace(c.rays)
    hit = full.hit
    r = c.rays
    cut = m.trace(r.origins, r.directions, t_max=np.where(hit, 0.5 * full.t, np.inf))
    c.expect(not cut.hit[hit].any(), "t_range", "a hit beyond t_max was reported")
    later = m.trace(r.origins, r.directions, t_min=np.where(hit, full.t * (1 + 1e-6) + 1e-9,
                                                             0.0))
    c.expect(np.all(~later.hit[hit] | (later.t[hit] > full.t[hit])), "t_range",
             "a hit before t_min was reported")


def check_agrees_with_direct(c: _Context) -> None:
    """On the kit's rays, hits agree with ``direct`` as the class's ``direct_agreement``
    states: the fraction of rays agreeing on hit or miss, and the p99 distance |dt| |d|
    relative to the scene size on rays both hit."""
    spec = dict(getattr(c.cls, "direct_agreement", None) or {})
    dparams = spec.get("direct_params")
    if dparams is None:
        dparams = {"N": c.params["N"]} if "N" in c.params else {}
    ref = registry.create("direct", **{**dparams, "threads": 1})
    ref.prepare(c.scene)
    m = c.make(1)
    m.prepare(c.scene)
    a, b = m.trace(c.rays), ref.trace(c.rays)
    pw = metrics.pairwise(vars(a), vars(b), c.rays.directions, c.scene.size)
    need = float(spec.get("hit_agreement", 0.999))
    c.expect(pw["hit_agreement"] >= need, "agrees_with_direct",
             f"hit/miss agreement with direct {dparams} is {pw['hit_agreement']:.5f} < {need}")
    c.expect(pw["n_common_hits"] > 0, "agrees_with_direct", "no ray hit with both methods")
    tol = float(spec.get("t_rel_p99", 1e-5))
    c.expect(pw["t_diff_p99"] <= tol, "agrees_with_direct",
             f"p99 |dt| |d| / scene size against direct {dparams} is {pw['t_diff_p99']:.3g} "
             f"> {tol}")


def check_bad_input(c: _Context) -> None:
    """Clear errors: trace before prepare (RuntimeError); an unknown parameter, a negative
    thread count, each of the class's ``bad_params`` and malformed rays (ValueError)."""
    c.raises(RuntimeError, "", "trace before prepare",
             lambda: c.make(1).trace(np.zeros((1, 3)), np.ones((1, 3))))
    c.raises(ValueError, "unknown parameter", "an unknown parameter",
             lambda: c.make(1, not_a_parameter=1))
    c.raises(ValueError, "threads", "threads=-1", lambda: c.make(-1))
    for bad in getattr(c.cls, "bad_params", ()):
        try:
            c.make(1, **bad)
        except ValueError:
            continue
        raise c.fail("bad_input", f"the parameters {bad} were accepted (expected ValueError)")
    m = c.make(1)
    m.prepare(c.scene)
    o, d = c.rays.origins[:4].copy(), c.rays.directions[:4].copy()
    o[2, 1] = np.nan
    c.raises(ValueError, "origins", "a NaN origin", lambda: m.trace(o, d))
    c.raises(ValueError, "directions", "3 directions for 4 origins",
             lambda: m.trace(c.rays.origins[:4], c.rays.directions[:3]))
    c.raises(ValueError, "directions", "zero-length directions",
             lambda: m.trace(c.rays.origins[:4], np.zeros((4, 3))))


CHECKS: dict[str, Callable[[_Context], None]] = {
    "attributes": check_attributes,
    "hits_contract": check_hits_contract,
    "deterministic": check_deterministic,
    "t_range": check_t_range,
    "agrees_with_direct": check_agrees_with_direct,
    "bad_input": check_bad_input,
}


def iter_checks(name_or_class: str | type[Method], **params: Any
                ) -> Iterator[tuple[str, Callable[[], None]]]:
    """(check name, zero-argument callable) for each check, for per-check test reports."""
    ctx = _Context(resolve(name_or_class), params)
    for check_name, fn in CHECKS.items():
        yield check_name, (lambda fn=fn: fn(ctx))


def check_method(name_or_class: str | type[Method], *, only: tuple[str, ...] | None = None,
                 **params: Any) -> list[str]:
    """Run every check (or those named in ``only``) on a method; ``params`` override its
    ``smoke_params``. Raises MethodCheckError (an AssertionError) naming the method and check
    on the first failure; returns the names of the checks passed."""
    unknown = set(only or ()) - set(CHECKS)
    if unknown:
        raise ValueError(f"only: unknown check(s) {sorted(unknown)}; known: {list(CHECKS)}")
    passed = []
    for check_name, run in iter_checks(name_or_class, **params):
        if only is None or check_name in only:
            run()
            passed.append(check_name)
    return passed


__all__ = ["CHECKS", "MethodCheckError", "check_method", "iter_checks", "kit_rays",
           "kit_scene"]
