"""A testing kit for methods, installed as ``dispbench.testing``: ``check_method`` runs the
Method contract, agreement with ``direct`` and the bad-input checks on any method, built-in or
plugged in, with no test edits (as scikit-learn's ``check_estimator`` does for estimators).

What a method is checked with comes from its class attributes (documented in
``methods/base.py``): ``smoke_params`` (a small instance it accepts), ``bad_params``
(parameter sets its constructor must reject), ``direct_agreement`` (how closely its hits
follow ``direct``'s, field by field) and ``concurrent_trace``. The checks never name a
method. Every field of the hits is checked: the contract's shapes and dtypes, the miss
encoding, t, prim, both barycentrics, the normal (unit, oriented like the base face), the
counters, the closed [t_min, t_max] interval, and agreement with ``direct`` and with the
brute-force oracle of ``harness/oracle.py``; and traces from two threads at once. A failure
names the method, the check and the first offending ray.

    from dispbench.testing import check_method
    check_method("direct")              # or a Method subclass, or check_method("march", N=8)
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from ..datasets import Rays, Scene, make_scene
from ..methods import registry
from ..methods.base import DIRECT_AGREEMENT, BuildStats, Hits, Method
from . import oracle

# The kit's scene and rays: the 20-face icosphere, and seeded rays from a sphere of radius
# 2.5 towards points near the centre, so that the set holds both hits and misses.
KIT_SCENE = "icosphere"
KIT_RAYS = 600
KIT_SEED = 11
# Above this level the brute-force oracle takes every BRUTE_STRIDE-th kit ray only (its cost
# grows as N^2 per face a ray meets: about a second at N = 256 on 150 rays on a 2-core VM).
BRUTE_FULL_LEVEL = 64
BRUTE_STRIDE = 4
# A per-ray difference above GROSS times a p99 bound fails on its own.
GROSS = 100.0
# The t_range check's step past a first hit, as a fraction of the scene's size (the kit's
# icosphere is about 2 across, so this stays well inside it).
PAST_MAX = 0.1
# The concurrency check's long calls (of 3 CONCURRENT_RAYS rays) and their rays per third.
CONCURRENT_ROUNDS = 3
CONCURRENT_RAYS = 2000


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


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def _expect_rays(c: _Context, bad: np.ndarray, check: str, why: Callable[[int], str]) -> None:
    """Fails ``check`` when any ray is ``bad``, naming the first one and how many."""
    if bad.any():
        i = _first(bad)
        raise c.fail(check, f"{why(i)} (first offending ray {i}; {int(bad.sum())} of "
                     f"{len(bad)} rays)")


def _face_normals(scene: Scene, prim: np.ndarray) -> np.ndarray:
    """Unit (p1 - p0) x (p2 - p0) of each base face named."""
    p = scene.vertices[scene.faces[prim]]
    g = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return g / np.linalg.norm(g, axis=1, keepdims=True)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between rows, in degrees (atan2: exact near 0 and 180, unlike arccos)."""
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1),
                                 np.einsum("ij,ij->i", a, b)))


def check_hits_contract(c: _Context) -> None:
    """prepare returns BuildStats; trace returns Hits of the contract's shapes and dtypes;
    misses encoded as t = +inf, prim = -1, bary (0, 0) and normal zero; hits with a finite t
    in [t_min, t_max], on a base face, base barycentrics inside the triangle, a unit normal
    oriented like the base face; counters int32 (n,) and >= 0; stats numbers;
    memory_bytes > 0; an empty ray set gives empty Hits."""
    m = c.make(1)
    stats = m.prepare(c.scene)
    c.expect(isinstance(stats, BuildStats) and stats.build_s >= 0, "hits_contract",
             f"prepare must return BuildStats with build_s >= 0, got {stats!r}")
    h = m.trace(c.rays)
    _expect_hits(c, h, c.rays, "hits_contract")
    hit = h.prim >= 0
    c.expect(0 < hit.sum() < len(hit), "hits_contract",
             f"{int(hit.sum())} of {len(hit)} kit rays hit; the set holds both hits and misses")
    mem = m.memory_bytes()
    c.expect(isinstance(mem, int) and mem > 0, "hits_contract",
             f"memory_bytes() must be an int > 0, got {mem!r}")
    empty = m.trace(np.zeros((0, 3)), np.zeros((0, 3)))
    _expect_hits(c, empty, Rays.make(np.zeros((0, 3)), np.zeros((0, 3))), "hits_contract")


def _expect_hits(c: _Context, h: Any, rays: Rays, check: str) -> None:
    """The contract of one trace's Hits on ``rays`` (everything that needs no reference)."""
    n = len(rays)
    c.expect(isinstance(h, Hits), check, f"trace must return Hits, got {type(h)}")
    for field, shape, dtype in (("t", (n,), np.float64), ("prim", (n,), np.int32),
                                ("bary", (n, 2), np.float64), ("normal", (n, 3), np.float64)):
        a = getattr(h, field)
        c.expect(isinstance(a, np.ndarray) and a.shape == shape and a.dtype == dtype, check,
                 f"Hits.{field}: expected a {shape} {np.dtype(dtype)} array, got "
                 f"{type(a).__name__} {getattr(a, 'shape', '')} {getattr(a, 'dtype', '')}")
    c.expect(isinstance(h.counters, dict) and isinstance(h.stats, dict), check,
             "Hits.counters and Hits.stats must be dicts")
    for key, v in h.counters.items():
        c.expect(isinstance(v, np.ndarray) and v.shape == (n,) and v.dtype == np.int32, check,
                 f"counter {key!r}: expected a ({n},) int32 array, got {type(v).__name__} "
                 f"{getattr(v, 'shape', '')} {getattr(v, 'dtype', '')}")
        _expect_rays(c, v < 0, check, lambda i, v=v, key=key:
                     f"counter {key!r} is a count, got {v[i]}")
    for key, v in h.stats.items():
        c.expect(isinstance(v, (int, float, np.integer, np.floating)) and
                 not isinstance(v, bool) and np.isfinite(v), check,
                 f"stat {key!r} must be a finite number (a whole-trace total), got {v!r}")
    miss = h.prim < 0
    _expect_rays(c, miss & (h.prim != -1), check, lambda i: f"a miss has prim -1, got "
                 f"{h.prim[i]}")
    _expect_rays(c, miss & ~(h.t == np.inf), check, lambda i: f"a miss has t = +inf, got "
                 f"t = {h.t[i]!r}")
    _expect_rays(c, miss & np.any(h.bary != 0, axis=1), check,
                 lambda i: f"a miss has bary (0, 0), got {h.bary[i]}")
    _expect_rays(c, miss & np.any(h.normal != 0, axis=1), check,
                 lambda i: f"a miss has a zero normal, got {h.normal[i]}")
    hit = ~miss
    _expect_rays(c, hit & ~np.isfinite(h.t), check, lambda i: f"a hit (prim {h.prim[i]}) "
                 f"has a finite t, got {h.t[i]}")
    _expect_rays(c, hit & (h.prim >= c.scene.num_faces), check,
                 lambda i: f"prim must index a base triangle (< {c.scene.num_faces}), got "
                 f"{h.prim[i]}")
    with np.errstate(invalid="ignore"):
        out = hit & ~((h.t >= rays.t_min) & (h.t <= rays.t_max))
    _expect_rays(c, out, check, lambda i: f"a hit's t lies in [t_min, t_max] = "
                 f"[{rays.t_min[i]}, {rays.t_max[i]}], got {h.t[i]}")
    b = h.bary
    a = 1 - b[:, 0] - b[:, 1]
    _expect_rays(c, hit & ~((b[:, 0] >= -1e-6) & (b[:, 1] >= -1e-6) & (a >= -1e-6)), check,
                 lambda i: f"base barycentrics (b, c) lie inside the triangle, got {b[i]}")
    length = np.linalg.norm(h.normal, axis=1)
    _expect_rays(c, hit & ~(np.abs(length - 1) <= 1e-5), check,
                 lambda i: f"a hit's normal is unit, got length {length[i]!r}")
    if hit.any():
        side = np.zeros(n)
        side[hit] = np.einsum("ij,ij->i", h.normal[hit], _face_normals(c.scene, h.prim[hit]))
        _expect_rays(c, hit & ~(side > 0), check, lambda i: "the normal is oriented like "
                     f"the base face ((p1 - p0) x (p2 - p0) of face {h.prim[i]}), whichever "
                     f"side the ray comes from; normal . face normal = {side[i]:.3g}")


def check_deterministic(c: _Context) -> None:
    """Two runs at 2 threads and one at 1 thread give bit-identical hits."""
    runs = []
    for threads in (1, 2, 2):
        m = c.make(threads)
        m.prepare(c.scene)
        runs.append(m.trace(c.rays))
    for other in runs[1:]:
        for field in ("prim", "t", "bary", "normal"):
            a, b = getattr(runs[0], field), getattr(other, field)
            diff = ~((a == b) | (np.isnan(a) & np.isnan(b)))
            if diff.ndim > 1:
                diff = diff.any(axis=1)
            _expect_rays(c, diff, "deterministic", lambda i, a=a, b=b, field=field:
                         f"Hits.{field} differs between runs or thread counts: {a[i]} vs "
                         f"{b[i]}")


def _spec(c: _Context) -> dict[str, Any]:
    return {**DIRECT_AGREEMENT, **dict(getattr(c.cls, "direct_agreement", None) or {})}


def _direct_params(c: _Context) -> dict[str, Any]:
    dparams = _spec(c).get("direct_params")
    if dparams is None:
        dparams = {"N": c.params["N"]} if "N" in c.params else {}
    return dict(dparams)


def _compare(c: _Context, check: str, what: str, h: Any, ref: Any, rays: Rays) -> None:
    """Every field of ``h`` against a reference's hits on the same rays, within the class's
    ``direct_agreement`` bounds: hit or miss, t, base face, both barycentrics, the normal."""
    spec = _spec(c)
    n = len(rays)
    hit, rhit = h.prim >= 0, ref.prim >= 0
    need = float(spec["hit_agreement"])
    agree = float(np.mean(hit == rhit)) if n else 1.0
    if agree < need:
        i = _first(hit != rhit)
        raise c.fail(check, f"hit/miss agreement with {what} is {agree:.5f} < {need} (first "
                     f"offending ray {i}: {'hit' if hit[i] else 'miss'} where {what} "
                     f"{'hits' if rhit[i] else 'misses'})")
    both = hit & rhit
    c.expect(both.any(), check, f"no ray hit with both the method and {what}")

    def p99_and_gross(err: np.ndarray, mask: np.ndarray, tol: float, name: str,
                      show: Callable[[int], str]) -> None:
        e = np.where(mask, err, 0.0)
        p99 = float(np.percentile(err[mask], 99)) if mask.any() else 0.0
        if p99 > tol:
            raise c.fail(check, f"p99 {name} against {what} is {p99:.3g} > {tol:.3g} (first "
                         f"offending ray {_first(e > tol)}: {show(_first(e > tol))})")
        _expect_rays(c, e > GROSS * tol, check, lambda i: f"{name} against {what} is "
                     f"{e[i]:.3g} > {GROSS:g} x {tol:.3g} on one ray: {show(i)}")

    dlen = np.linalg.norm(rays.directions, axis=1)
    with np.errstate(invalid="ignore"):
        dt = np.abs(h.t - ref.t) * dlen / c.scene.size
    p99_and_gross(dt, both, float(spec["t_rel_p99"]), "|dt| |d| / scene size",
                  lambda i: f"t = {h.t[i]!r}, {what} {ref.t[i]!r}")
    # A hit on an edge shared by two faces may name either face, with barycentrics near the
    # edge of each; anywhere else the face must be the reference's.
    bary_tol = float(spec["bary_p99"])

    def edge_distance(b: np.ndarray) -> np.ndarray:
        return np.minimum(np.minimum(b[:, 0], b[:, 1]), 1 - b[:, 0] - b[:, 1])

    other = both & (h.prim != ref.prim)
    near_edge = (edge_distance(h.bary) <= GROSS * bary_tol) & \
        (edge_distance(ref.bary) <= GROSS * bary_tol)
    _expect_rays(c, other & ~near_edge, check, lambda i: f"base face {h.prim[i]} where "
                 f"{what} hits face {ref.prim[i]} away from their edges (bary {h.bary[i]}, "
                 f"{what} {ref.bary[i]})")
    same = both & (h.prim == ref.prim)
    db = np.abs(h.bary - ref.bary).max(axis=1)
    p99_and_gross(db, same, bary_tol, "max(|db|, |dc|)",
                  lambda i: f"bary (b, c) = {h.bary[i]}, {what} {ref.bary[i]}")
    ang = np.zeros(n)
    ang[both] = _angle_deg(h.normal[both], ref.normal[both])
    p99_and_gross(ang, both, float(spec["normal_deg_p99"]), "normal angle (degrees)",
                  lambda i: f"normal {h.normal[i]}, {what} {ref.normal[i]}")


def _reference(c: _Context, rays: Rays) -> Hits:
    ref = registry.create("direct", **{**_direct_params(c), "threads": 1})
    ref.prepare(c.scene)
    return ref.trace(rays)


def check_t_range(c: _Context) -> None:
    """The closed interval [t_min, t_max]: a hit beyond t_max is not reported, one at
    exactly t_max or t_min is (unless ``direct_agreement["closed_interval"]`` is False);
    with t_min past a ray's first hit the next surface along it is reported (all fields as
    ``direct`` with the same bounds)."""
    m = c.make(1)
    m.prepare(c.scene)
    full = m.trace(c.rays)
    hit = full.hit
    r = c.rays
    cut = m.trace(r.origins, r.directions, t_max=np.where(hit, 0.5 * full.t, np.inf))
    _expect_rays(c, hit & cut.hit, "t_range", lambda i: f"a hit at t = {cut.t[i]} beyond "
                 f"t_max = {0.5 * full.t[i]} was reported")
    if _spec(c)["closed_interval"]:
        at_max = m.trace(r.origins, r.directions, t_max=np.where(hit, full.t, 1.0))
        _expect_rays(c, hit & ~(at_max.t == full.t), "t_range", lambda i: f"with t_max = "
                     f"its hit's t = {full.t[i]!r} (closed interval) the hit became "
                     f"{at_max.t[i]!r}")
        at_min = m.trace(r.origins, r.directions, t_min=np.where(hit, full.t, 0.0))
        _expect_rays(c, hit & ~(at_min.t == full.t), "t_range", lambda i: f"with t_min = "
                     f"its hit's t = {full.t[i]!r} (closed interval) the hit became "
                     f"{at_min.t[i]!r}")
    # Past the first hit (inside the closed surface) the ray leaves by the far side. The step
    # past it is well beyond the t bound, so that the reference's first hit is behind too, but
    # at most PAST_MAX of the scene's size: a loose bound (a method tracing another
    # tessellation) would otherwise step past the far side as well.
    past = min(GROSS * float(_spec(c)["t_rel_p99"]), PAST_MAX) * c.scene.size / np.linalg.norm(
        r.directions, axis=1)
    later = Rays.make(r.origins, r.directions,
                      np.where(hit, full.t * (1 + 1e-6) + past, 0.0),
                      np.where(hit, np.inf, 0.5))
    h = m.trace(later)
    _expect_hits(c, h, later, "t_range")
    _expect_rays(c, hit & h.hit & ~(h.t > full.t), "t_range", lambda i: f"a hit at "
                 f"t = {h.t[i]} before t_min = {later.t_min[i]} was reported")
    _compare(c, "t_range", "direct with the same t_min, t_max", h, _reference(c, later), later)


def check_agrees_with_direct(c: _Context) -> None:
    """On the kit's rays every field agrees with ``direct`` as the class's
    ``direct_agreement`` states (see ``_compare``)."""
    m = c.make(1)
    m.prepare(c.scene)
    _compare(c, "agrees_with_direct", f"direct {_direct_params(c)}", m.trace(c.rays),
             _reference(c, c.rays), c.rays)


def check_agrees_with_brute_force(c: _Context) -> None:
    """Every field agrees with the brute-force oracle (``harness/oracle.py``: every
    micro-triangle of the level-N surface, in numpy) at the level ``direct`` is compared at,
    within the same bounds; above level BRUTE_FULL_LEVEL on every BRUTE_STRIDE-th ray."""
    N = _direct_params(c).get("N", c.params.get("N", 1))
    c.expect(isinstance(N, (int, np.integer)), "agrees_with_brute_force",
             f"the oracle needs one level for all faces, got N = {N!r}")
    rays = c.rays
    if N > BRUTE_FULL_LEVEL:
        rays = rays.subset(np.arange(0, len(rays), BRUTE_STRIDE))
    m = c.make(1)
    m.prepare(c.scene)
    ref = oracle.first_hits(oracle.micro_surface(c.scene, int(N)), rays)
    _compare(c, "agrees_with_brute_force", f"brute force at N = {N}", m.trace(rays), ref,
             rays)


def _same_hits(a: Hits, b: Hits, counters: bool) -> str | None:
    """Why ``a`` and ``b`` are not bitwise the same (None when they are)."""
    for field in ("t", "prim", "bary", "normal"):
        x, y = getattr(a, field), getattr(b, field)
        if x.shape != y.shape or x.dtype != y.dtype:
            return f"Hits.{field} has shape/dtype {x.shape} {x.dtype}, not {y.shape} {y.dtype}"
        diff = x.view(np.uint8).reshape(len(x), -1) != y.view(np.uint8).reshape(len(y), -1)
        if diff.any():
            i = _first(diff.any(axis=1))
            return f"Hits.{field} differs (first offending ray {i}: {x[i]} vs {y[i]})"
    if counters:
        for key in b.counters:
            x, y = a.counters.get(key), b.counters[key]
            if x is None or not np.array_equal(x, y):
                return f"counter {key!r} differs"
    return None


def check_concurrent(c: _Context) -> None:
    """One object traced from two threads at once gives bitwise the hits (and, where two
    sequential runs agree on them, the counters) of the same calls made one after the other:
    one thread traces a long ray set CONCURRENT_ROUNDS times while the other traces short
    ones until it is done, so that their calls overlap whatever their speed; then again with
    the second thread calling ``prepare`` midway (it must wait for, or be refused during,
    the running trace). A method may refuse a concurrent call with a RuntimeError saying
    so (see the Method docstring's concurrency contract)."""
    m = c.make(2)
    m.prepare(c.scene)
    big = kit_rays(3 * CONCURRENT_RAYS, seed=KIT_SEED + 1)
    sets = [big.subset(np.arange(k, len(big), 3)) for k in range(3)]
    seq = {"long": m.trace(big), **{k: m.trace(r) for k, r in enumerate(sets)}}
    again = {"long": m.trace(big), **{k: m.trace(r) for k, r in enumerate(sets)}}
    counters = getattr(c.cls, "deterministic_counters", True) and all(
        _same_hits(again[k], seq[k], True) is None for k in seq)
    got: list[tuple[Any, Hits]] = []
    errors: list[BaseException] = []
    lock = threading.Lock()

    def run(fn: Callable[[], None], done: threading.Event) -> Callable[[], None]:
        def target() -> None:
            try:
                fn()
            except BaseException as e:  # noqa: BLE001 - reported below
                with lock:
                    errors.append(e)
            finally:
                done.set()
        return target

    for midway in (False, True):
        got.clear()
        errors.clear()
        start, long_done, short_done = threading.Barrier(2), threading.Event(), \
            threading.Event()

        def long_calls(start: threading.Barrier = start) -> None:
            start.wait()
            for _ in range(CONCURRENT_ROUNDS):
                h = m.trace(big)
                with lock:
                    got.append(("long", h))

        def short_calls(midway: bool = midway, long_done: threading.Event = long_done,
                        start: threading.Barrier = start) -> None:
            start.wait()
            k = 0
            while not long_done.is_set() or k < 3:
                h = m.trace(sets[k % 3])
                with lock:
                    got.append((k % 3, h))
                k += 1
                if midway and k == 1:
                    m.prepare(c.scene)

        threads = [threading.Thread(target=run(long_calls, long_done)),
                   threading.Thread(target=run(short_calls, short_done))]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=120)
        c.expect(not any(t.is_alive() for t in threads), "concurrent",
                 "two threads tracing one object did not finish within 120 s (deadlock?)")
        for e in errors:
            refused = isinstance(e, RuntimeError) and "concurren" in str(e).lower()
            c.expect(refused, "concurrent", f"a call from a second thread raised "
                     f"{type(e).__name__}: {e} (a method may refuse concurrent calls only "
                     f"with a RuntimeError saying so)")
        for k, h in got:
            why = _same_hits(h, seq[k], counters)
            c.expect(why is None, "concurrent", f"ray set {k!r} traced while another thread "
                     f"{'prepared and ' if midway else ''}traced the same object: {why}")
    c.expect(_same_hits(m.trace(sets[0]), seq[0], counters) is None, "concurrent",
             "after the concurrent calls a sequential trace gives other hits")


def update_scenes(base: Scene) -> list[tuple[str, Scene, Scene, np.ndarray | None]]:
    """The update check's edits of ``base``'s mesh: (what, scene A, scene B, faces to name).
    An amplitude and noise change (every face), and a texture edited in a rectangle of its uv
    (the faces ``faces_touched_by`` names), on face-varying spherical uv with seams."""
    from ..datasets.edits import edit_texture

    def on(spec: dict[str, Any], uv: Any = None) -> Scene:
        return Scene(base.vertices, base.faces, base.normals, displacement=spec, uv=uv,
                     name=f"{base.name}-update")

    noisy = {"type": "sum", "terms": [{"type": "sphere", "radius": 1.0}, {
        "type": "noise", "amplitude": 0.04, "frequency": 2.0, "seed": 1}]}
    louder = {"type": "sum", "terms": [{"type": "sphere", "radius": 1.0}, {
        "type": "noise", "amplitude": 0.06, "frequency": 2.0, "seed": 2}]}
    p = base.vertices[base.faces] / np.linalg.norm(base.vertices[base.faces], axis=2,
                                                   keepdims=True)
    uv = np.stack([0.5 + np.arctan2(p[..., 1], p[..., 0]) / (2 * np.pi),
                   np.arccos(np.clip(p[..., 2], -1, 1)) / np.pi], axis=2)
    img = np.random.default_rng(KIT_SEED).random((16, 16))
    tex = {"type": "sum", "terms": [{"type": "sphere", "radius": 1.0}, {
        "type": "texture", "image": img, "amplitude": 0.05, "wrap": "repeat"}]}
    rect = (0.2, 0.3, 0.55, 0.7)
    a = on(tex, uv)
    b = on(edit_texture(a.displacement, rect, lambda x: 1.0 - x), uv)
    return [("noise amplitude and seed", on(noisy), on(louder), None),
            ("texture rectangle", a, b, a.faces_touched_by(rect))]


def check_update(c: _Context) -> None:
    """``update`` gives, bitwise, the hits of a fresh ``prepare`` on the edited scene (prepare
    on A, update to B, compare with prepare on B), and refuses a stale ``faces`` (an edit
    outside the faces named) with a ValueError, leaving the method as it was."""
    for what, a, b, faces in update_scenes(c.scene):
        m = c.make(1)
        m.prepare(a)
        before = m.trace(c.rays)
        changed = a.changed_faces(b)
        if changed.size:
            victim = int(changed[-1])
            named = np.setdiff1d(changed if faces is None else faces, [victim])
            try:
                m.update(b, named)
            except ValueError as e:
                c.expect(f"face {victim}" in str(e), "update",
                         f"{what}: the stale update's error {str(e)!r} does not name face "
                         f"{victim}")
            else:
                raise c.fail("update", f"{what}: update(scene, faces) accepted faces that "
                             f"leave out face {victim}, whose displacement changed")
            why = _same_hits(m.trace(c.rays), before, counters=False)
            c.expect(why is None, "update", f"{what}: a refused update changed the hits: {why}")
        stats = m.update(b, faces)
        c.expect(isinstance(stats, BuildStats), "update",
                 f"update must return BuildStats, got {type(stats).__name__}")
        got = m.trace(c.rays)
        fresh = c.make(1)
        fresh.prepare(b)
        why = _same_hits(got, fresh.trace(c.rays), counters=False)
        c.expect(why is None, "update", f"{what}: after update, the hits are not those of a "
                 f"fresh prepare on the new scene: {why}")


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
    "agrees_with_brute_force": check_agrees_with_brute_force,
    "concurrent": check_concurrent,
    "update": check_update,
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
