"""The Method contract every strategy implements, and the Hits it reports."""

from __future__ import annotations

import abc
import contextlib
import functools
import os
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..datasets import Rays, Scene
from ..datasets.validation import check_int, check_int_array

# per_face_level: re-exported for callers that import it from here (harness/tools).
from .level import Level, check_level, level_label, resolve_level
from .level import per_face_level as per_face_level

# Most threads a method may be asked for (each is a real std::thread / Python thread).
MAX_THREADS = 1024

# The testing kit's default bounds on agreement with ``direct`` (and its brute-force oracle)
# for a method tracing the level-N micro-surface; a class's ``direct_agreement`` overrides
# some or all keys (see Method). Exact double methods agree to ~1e-15; these leave room for
# a float32 plug-in (Embree: t, barycentrics ~1e-7, normals ~1e-5 degrees).
DIRECT_AGREEMENT: dict[str, Any] = {
    "direct_params": None, "hit_agreement": 0.999, "t_rel_p99": 1e-5, "bary_p99": 1e-5,
    "normal_deg_p99": 1e-3, "closed_interval": True}


@dataclass
class Hits:
    """First hits of a ray set, in base-triangle terms so that methods compare ray by ray.

    t (n,) float64, the ray parameter of the hit point o + t d (not a distance: directions
    need not be unit), +inf for a miss; prim (n,) int32 base triangle, -1 for a miss;
    bary (n,2) float64 base barycentrics (b, c) of the hit (the hit point's a p0 + b p1 + c p2
    with a = 1 - b - c; (0, 0) for a miss); normal (n,3) float64 unit geometric normal of the
    hit micro-triangle, oriented like its base face (towards the side of
    (p1 - p0) x (p2 - p0), whichever side the ray comes from; zero for a miss); counters:
    per-ray int32 (n,) arrays (cells, steps, ...); stats: whole-trace diagnostic totals (walk
    overruns, ...).
    """

    t: np.ndarray
    prim: np.ndarray
    bary: np.ndarray
    normal: np.ndarray
    counters: dict[str, np.ndarray] = field(default_factory=dict)
    stats: dict[str, int] = field(default_factory=dict)

    @property
    def hit(self) -> np.ndarray:
        """Boolean mask of rays that hit."""
        return self.prim >= 0

    def points(self, rays: Rays) -> np.ndarray:
        """Hit points o + t d (NaN rows for misses)."""
        t = np.where(self.hit, self.t, np.nan)
        return rays.origins + t[:, None] * rays.directions

    def __len__(self) -> int:
        return int(len(self.t))

    def to_pandas(self, rays: Rays | None = None) -> Any:
        """A tidy ``pandas.DataFrame``, one row per ray: ``hit``, ``t``, ``prim``, ``b``, ``c``,
        ``nx``/``ny``/``nz``, one column per counter, and with ``rays`` the hit point
        ``x``/``y``/``z`` (NaN for a miss)."""
        import pandas as pd

        cols: dict[str, Any] = {"hit": self.hit, "t": self.t, "prim": self.prim,
                                "b": self.bary[:, 0], "c": self.bary[:, 1],
                                "nx": self.normal[:, 0], "ny": self.normal[:, 1],
                                "nz": self.normal[:, 2]}
        if rays is not None:
            if len(rays) != len(self):
                raise ValueError(f"rays: {len(rays)} rays for {len(self)} hits (pass the rays "
                                 "that were traced)")
            p = self.points(rays)
            cols.update(x=p[:, 0], y=p[:, 1], z=p[:, 2])
        cols.update({k: np.asarray(v) for k, v in self.counters.items()})
        return pd.DataFrame(cols)


@dataclass
class BuildStats:
    """What ``prepare`` reports: seconds spent and what was built."""

    build_s: float = 0.0
    memory_bytes: int = 0
    micro_triangles: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


class Method(abc.ABC):
    """A ray-tracing strategy for displaced meshes.

    Subclasses set ``name`` (the registry key, equal to the folder name), ``knob`` (the detail
    parameter), ``description`` and ``params`` (parameter -> help text), validate their
    parameters in ``__init__`` (ValueError naming the parameter), do all build work in
    ``prepare`` and trace in ``_trace``.

    Three more class attributes tell the testing kit (``dispbench.testing.check_method``,
    run on every registered method by ``tests/test_contract.py``) how to test the method, so
    that no test names it (and ``concurrent_trace``, below, what its traces may share):

    - ``smoke_params``: parameters (without ``threads``) of a small instance the method
      accepts, traced on the kit's 20-face icosphere; e.g. ``{"N": 4}``, or ``{"N": 8}`` for a
      method that accepts only N = 8. Every key must be documented in ``params``.
    - ``bad_params``: parameter sets ``__init__`` must reject with a ValueError, e.g.
      ``({"N": 0},)``.
    - ``direct_agreement``: how closely the hits follow ``direct``'s on the kit's rays, a dict
      with ``direct_params`` (``direct``'s parameters; None = ``direct`` at the smoke
      ``N``), ``hit_agreement`` (the least fraction of rays agreeing on hit or miss) and
      ``t_rel_p99`` (the largest p99 of |dt| |d| / scene size on rays both hit). A method
      that intersects the level-N micro-surface states tight values; one that approximates
      another surface names the ``direct`` level it is closest to and looser bounds. The kit
      compares every field of the hits, against ``direct`` and against its brute-force oracle
      (``harness/oracle.py``) at that level, with three further keys: ``bary_p99`` (the largest
      p99 of max(|db|, |dc|) on rays hitting the same face), ``normal_deg_p99`` (the
      largest p99 of the angle between the normals, in degrees) and ``closed_interval``
      (True: a hit at exactly t_min or t_max is reported, with its t unchanged; False for a
      method whose root at t_min may fall either side of it). Keys left out take the
      defaults of ``DIRECT_AGREEMENT``. No single ray may differ by more than 100 times a p99
      bound, and a hit may name another base face than the reference's only where both lie
      within 100 ``bary_p99`` of their faces' edges (a hit on a shared edge belongs to
      either face).

    Concurrency (contract): one method object may be shared by several Python threads.
    ``trace`` calls from several threads give, bitwise, the hits that the same calls made one
    after the other give; ``prepare`` waits for the traces running on the object and traces
    started during a ``prepare`` wait for it (``Method.trace`` and every subclass's
    ``prepare`` hold a per-object guard; a thread may nest calls, e.g. a ``prepare`` that
    traces). A class states which guard its traces need in ``concurrent_trace``:

    - ``True``: ``_trace`` only reads what ``prepare`` built (per-call state lives in the call,
      as in the C++ tracers, whose kernels are ``const`` per ray or, for ``cache``, lock their
      own mutable state), so traces run at once.
    - ``False`` (the default, safe for a plug-in that keeps scratch state on ``self``):
      ``Method.trace`` runs one call at a time on the object; other callers wait.

    A method may instead refuse a concurrent call with a RuntimeError saying so. The testing
    kit's ``concurrent`` check traces from two threads at once and compares bitwise.

    Updates (contract): ``update(scene, faces)`` moves a prepared method to an edited scene
    over the same base mesh, and the hits afterwards are bitwise a fresh ``prepare(scene)``'s.
    ``Method.update`` refuses a stale ``faces`` (a face whose displacement changed but is not
    named: ``Scene.changed_faces``) with a ValueError before anything changes, then calls
    ``_update(scene, faces)``, whose default is a full ``prepare``; a subclass overrides
    ``_update`` to reuse what the unnamed faces keep. The kit's ``update`` check compares an
    update with a fresh build and tries a stale one (docs/plugins.md, "Updates").

    What the harness reads (so that its tables, plots, leak benchmark and units name no
    method; every default suits a plug-in, which then appears in every table and plot):

    - ``plot_style``: matplotlib keyword arguments of the method's lines (``color``,
      ``marker``, ``ms``, ``lw``, ``ls``, ``alpha``, ``zorder``); keys left out (all of them by
      default) are derived from the name alone (``harness/figures/style.py``: a colour no
      built-in method uses and a marker, the same in every run).
    - ``work_counters``: the per-ray counters (names among the Hits counters) whose means
      summed are the method's "work per ray" (``plot_cells_nodes_vs_n``); () = none drawn.
    - ``crossover_role``: ``"baseline"`` for a method tracing pre-tessellated triangles, which
      the crossover tables set the others against; ``"displaced"`` for a method tracing the
      displaced surface without storing its micro-triangles, which they set against each
      baseline; None (the default) = in neither.
    - ``references``: methods a comparison table and plot of this method's own (the
      geometry-cache table, ``harness/tables_cache.py``) trace beside it on the same rays; ()
      = it has no such table.
    - ``leak_benchmark``: whether ``dispbench leaks`` traces it by default (False: a plug-in
      is traced only when named with ``--method``).
    - ``bytes_per_micro_triangle``: the method's own model of the bytes one stored
      micro-triangle costs (None: it has none); the first registered method with one, and its
      measured rows, give the "storing them would need" figures of the tables and plots.
    """

    name: ClassVar[str]
    knob: ClassVar[str]
    description: ClassVar[str]
    params: ClassVar[dict[str, str]]
    smoke_params: ClassVar[dict[str, Any]] = {}
    bad_params: ClassVar[tuple[dict[str, Any], ...]] = ()
    direct_agreement: ClassVar[dict[str, Any]] = DIRECT_AGREEMENT
    concurrent_trace: ClassVar[bool] = False
    # Whether two identical calls give the same per-ray counters (the hits always must). False
    # for a method whose counters record state that depends on thread scheduling (cache: which
    # of its per-thread caches held a face); check_method then compares hits only.
    deterministic_counters: ClassVar[bool] = True

    # What the harness's tables, plots, leak benchmark and units read (harness/declared.py),
    # so that none of them names a method; see "What the harness reads" in the docstring.
    plot_style: ClassVar[dict[str, Any]] = {}
    work_counters: ClassVar[tuple[str, ...]] = ()
    crossover_role: ClassVar[str | None] = None
    references: ClassVar[tuple[str, ...]] = ()
    leak_benchmark: ClassVar[bool] = False
    bytes_per_micro_triangle: ClassVar[float | None] = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        prep = cls.__dict__.get("prepare")
        if prep is not None and not getattr(prep, "__isabstractmethod__", False) and \
                not getattr(prep, "_call_guarded", False):
            cls.prepare = _guarded_prepare(prep)  # type: ignore[method-assign]

    def __init__(self, threads: int = 0, **unknown: Any) -> None:
        if unknown:
            raise ValueError(
                f"{self.name}: unknown parameter(s) {sorted(unknown)}; "
                f"known: {sorted(self.params)}"
            )
        self.threads = check_threads(threads)
        self.scene: Scene | None = None

    @abc.abstractmethod
    def prepare(self, scene: Scene) -> BuildStats:
        """Do all build work for ``scene`` (timed as build time)."""

    @abc.abstractmethod
    def _trace(self, rays: Rays) -> Hits:
        """Trace validated rays (timed as trace time)."""

    @abc.abstractmethod
    def memory_bytes(self) -> int:
        """Bytes this method holds for the prepared scene."""

    def trace(
        self,
        origins: Any,
        directions: Any = None,
        t_min: Any = None,
        t_max: Any = None,
    ) -> Hits:
        """First hits of rays ``origins + t * directions``, t in [t_min, t_max].

        ``origins`` may also be a ``Rays``. Inputs of any real dtype are validated and
        converted once.
        """
        if self.scene is None:
            raise RuntimeError(f"{self.name}: call prepare(scene) before trace()")
        if isinstance(origins, Rays):
            given = [k for k, v in (("directions", directions), ("t_min", t_min),
                                    ("t_max", t_max)) if v is not None]
            if given:  # a Rays carries its own t range: a second one would be ignored
                raise ValueError(f"{', '.join(given)}: a Rays carries its own directions and "
                                 "t range; pass Rays.make(origins, directions, t_min, t_max) "
                                 "or plain arrays, not both")
            rays = origins
        else:
            if directions is None:
                raise ValueError("directions: required unless origins is a Rays")
            rays = Rays.make(origins, directions, t_min, t_max)
        with _call_guard(self).hold(exclusive=not self.concurrent_trace):
            return self._trace(rays)

    def update(self, scene: Scene, faces: Any = None) -> BuildStats:
        """Make the prepared method trace ``scene``: the prepared scene's base mesh (vertices,
        faces, normals, uv) with a changed displacement (another amplitude or seed, another
        texture image, a texture edited in a rectangle), reusing what it can. ``faces`` names
        the base faces whose heights may have changed (None: all); after a texture edit,
        ``scene.faces_touched_by(uv_rect)`` names them.

        Promise: after ``update`` the hits are bitwise those of a fresh ``prepare(scene)``.
        A stale ``faces`` is refused, never traced: ``update`` first compares the two scenes'
        compiled programs and bounds (``Scene.changed_faces``, conservative, O(program
        size)) and raises a ValueError naming a face that may have changed but is not in
        ``faces``; a scene over another base mesh is refused the same way. The method is left
        as it was when ``update`` raises.

        Subclasses implement ``_update(scene, faces)`` (faces a sorted int32 array, already
        checked); its default is a full ``prepare(scene)``. Timed as build time."""
        require_scene(self.name, scene)
        with _call_guard(self).hold(exclusive=True):
            if self.scene is None:
                raise RuntimeError(f"{self.name}: call prepare(scene) before update()")
            F = self.scene.num_faces
            if faces is None:
                ids = np.arange(F, dtype=np.int32)
            else:
                ids = np.unique(check_int_array("faces", faces, 0, F - 1, "face id", (None,))
                                ).astype(np.int32)
            from ..datasets.edits import stale_face

            stale = stale_face(self.scene, scene, ids)
            if stale is not None:
                raise ValueError(
                    f"faces: face {stale}'s displacement changed (Scene.changed_faces) but it "
                    f"is not among the {len(ids)} faces named; pass it (or faces=None) to "
                    "update")
            return self._update(scene, ids)

    def _update(self, scene: Scene, faces: np.ndarray) -> BuildStats:
        """The work of ``update`` (``faces`` checked, sorted int32): a full ``prepare``
        unless a subclass reuses more."""
        return self.prepare(scene)

    def config(self) -> dict[str, Any]:
        """The parameters this instance was made with (for results rows)."""
        return {"threads": self.threads}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.config().items())
        return f"{type(self).__name__}({args})"


class _CallGuard:
    """Per-object readers-writer guard of ``trace`` and ``prepare``: shared holders (traces of
    a ``concurrent_trace`` method) run together, an exclusive holder (``prepare``, or a trace
    of any other method) runs alone. Exclusive holders are served in the order they asked
    (so that a thread calling ``trace`` in a loop cannot starve another), and go before new
    shared ones (so that a stream of traces cannot starve a ``prepare``); a thread already
    holding the guard may take it again (nested calls)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._owner: int | None = None   # thread holding it exclusively
        self._depth = 0                  # its nesting depth
        self._shared: Counter[int] = Counter()  # thread -> shared nesting depth
        self._queue: deque[object] = deque()    # exclusive holders waiting, in order

    @contextlib.contextmanager
    def hold(self, exclusive: bool) -> Iterator[None]:
        me = threading.get_ident()
        with self._cond:
            if self._owner == me:
                self._depth += 1
                mode = "nested"
            elif exclusive:
                if self._shared[me]:
                    raise RuntimeError("prepare called from inside trace on the same object "
                                       "(it would wait for itself)")
                turn = object()
                self._queue.append(turn)
                try:
                    while self._owner is not None or self._shared or self._queue[0] is not turn:
                        self._cond.wait()
                finally:
                    self._queue.remove(turn)
                    self._cond.notify_all()
                self._owner, self._depth = me, 1
                mode = "exclusive"
            else:
                if not self._shared[me]:
                    while self._owner is not None or self._queue:
                        self._cond.wait()
                self._shared[me] += 1
                mode = "shared"
        try:
            yield
        finally:
            with self._cond:
                if mode == "shared":
                    self._shared[me] -= 1
                    if not self._shared[me]:
                        del self._shared[me]
                else:
                    self._depth -= 1
                    if not self._depth:
                        self._owner = None
                self._cond.notify_all()


_GUARD_LOCK = threading.Lock()


def _call_guard(m: Method) -> _CallGuard:
    """The object's guard, made on first use (so that a subclass need not call
    ``Method.__init__`` first)."""
    g = m.__dict__.get("_call_guard_")
    if g is None:
        with _GUARD_LOCK:
            g = m.__dict__.setdefault("_call_guard_", _CallGuard())
    return g


def _guarded_prepare(prepare: Callable[..., BuildStats]) -> Callable[..., BuildStats]:
    """``prepare`` holding the object's guard exclusively (Method.__init_subclass__ wraps
    every subclass's own ``prepare`` with it)."""

    @functools.wraps(prepare)
    def guarded(self: Method, *args: Any, **kwargs: Any) -> BuildStats:
        with _call_guard(self).hold(exclusive=True):
            return prepare(self, *args, **kwargs)

    guarded._call_guarded = True  # type: ignore[attr-defined]
    return guarded


class LevelMethod(Method):
    """A method whose detail knob is the level N (methods/level.py: an int, one level per
    face, ``"per-face"`` or ``"screen"``), checked here and resolved per scene at prepare."""

    knob: ClassVar[str] = "N"
    params: ClassVar[dict[str, str]] = {
        "N": "detail level: N^2 micro-triangles per base triangle (int, one per face, "
             "'per-face': the scene's meta['N_per_face'], or 'screen': per face from the "
             "scene's camera, micro-edges about a pixel)",
        "threads": "worker threads (0 = all cores)",
    }
    smoke_params: ClassVar[dict[str, Any]] = {"N": 4}
    bad_params: ClassVar[tuple[dict[str, Any], ...]] = ({"N": 0}, {"N": 2.5}, {"N": "4"})

    def __init__(self, N: Any = 16, threads: int = 0, **unknown: Any) -> None:
        super().__init__(threads=threads, **unknown)
        self.N: Level = check_level(N)

    def levels(self, scene: Scene) -> np.ndarray:
        """This instance's level for each face of ``scene``, as (F,) int32
        (``methods.level.resolve_level``)."""
        require_scene(self.name, scene)
        return resolve_level(self.N, scene)

    def config(self) -> dict[str, Any]:
        return {"N": level_label(self.N), "threads": self.threads}


class CoreTracerMethod(LevelMethod):
    """A LevelMethod whose prepared state is one C++ tracer object (``self._tracer``, bound
    through ``methods/core/src/tracer_binding.hpp``) with ``trace(origins, directions, tmin,
    tmax, threads)`` and ``memory_bytes()``; subclasses name the per-ray counters and
    whole-trace stats its result dict carries, and build it with ``_build``. Its traces run
    concurrently (``concurrent_trace``): a kernel with state that rays write must guard it
    (``begin_trace`` in tracer_binding.hpp returns a lock held over the call)."""

    counter_names: ClassVar[tuple[str, ...]] = ()
    stat_names: ClassVar[tuple[str, ...]] = ()
    # A C++ tracer's trace writes only per-call state (kernels' per-ray trace is const, or
    # locks what it writes, as cache's does), and the GIL is released over the rays.
    concurrent_trace: ClassVar[bool] = True
    _tracer: Any = None
    _micro: int = 0

    def _build(self, scene: Scene, tracer: Any, **params: Any) -> np.ndarray:
        """Build the C++ ``tracer`` class on ``scene``'s shared ``SceneData`` at this
        instance's levels, with the method's ``params``; returns the levels."""
        levels = self.levels(scene)
        self._tracer = tracer(**core_tracer_args(scene, levels), **params)
        self.scene = scene
        self._micro = micro_triangle_count(levels)
        return levels

    def _trace(self, rays: Rays) -> Hits:
        check_ray_reach(self.name, self.scene, rays)
        r = self._tracer.trace(rays.origins, rays.directions, rays.t_min, rays.t_max,
                               self.threads)
        return core_hits(r, self.counter_names, self.stat_names)

    def memory_bytes(self) -> int:
        return 0 if self._tracer is None else int(self._tracer.memory_bytes())

    def _update(self, scene: Scene, faces: np.ndarray) -> BuildStats:
        """The C++ tracer's own ``update`` where its kernel has one (tracer_binding.hpp's
        ``HasUpdate``: it rebuilds what the named faces' heights change, bitwise the build on
        ``scene``), else a full ``prepare``."""
        if self._tracer is None or not hasattr(self._tracer, "update"):
            return self.prepare(scene)
        t0 = time.perf_counter()
        try:
            self._tracer.update(scene.core, np.ascontiguousarray(faces, np.int32), self.threads)
        except ValueError as e:
            # A scene far from unit size is traced in a power-of-two frame
            # (tracer_binding.hpp); an edit that moves it leaves the tracer unchanged and
            # asks for the build a fresh prepare would make.
            if "moves the scene's internal frame" not in str(e):
                raise
            return self.prepare(scene)
        self.scene = scene
        return BuildStats(time.perf_counter() - t0, self.memory_bytes(), self._micro,
                          extra={"updated_faces": int(len(faces))})


# A ray that meets the scene farther than this many scene radii from its origin cannot have its
# hit point resolved to 2^-18 of the scene in double (t's rounding, 2^-52 of the distance,
# exceeds it): pretess refuses the same (its frame, tessellate.hpp).
MAX_REACH_RADII = 2.0**34


def _reach_sphere(scene: Scene) -> tuple[np.ndarray, float]:
    """Centre and radius of a sphere holding the scene's shell (vertex box, plus the largest
    height along the longest normal)."""
    lo, hi = scene.vertices.min(axis=0), scene.vertices.max(axis=0)
    c = 0.5 * lo + 0.5 * hi
    h = float(max(np.abs(scene.h_lo).max(initial=0.0), np.abs(scene.h_hi).max(initial=0.0)))
    n = float(np.abs(scene.normals).max(initial=0.0)) * np.sqrt(3.0)
    return c, 0.5 * scene.size + h * n


def check_ray_reach(name: str, scene: Scene | None, rays: Rays,
                    max_radii: float = MAX_REACH_RADII, why: str = "a double t") -> None:
    """Refuse (ValueError naming the first such ray) rays that can reach the scene from
    farther than ``max_radii`` scene radii (default MAX_REACH_RADII): their double t resolves
    less than 2^-18 of the scene's size (at 1e20 unit-scene radii t is off by 1e4, and a
    method may miss). Costs two reductions per trace when every origin is near (the common
    case)."""
    if scene is None or len(rays) == 0:
        return
    c, R = _reach_sphere(scene)
    lim = max_radii * R
    o = rays.origins
    if max(float(o.max()), -float(o.min())) <= lim - float(np.abs(c).max()):
        return
    w = c[None, :] - o
    dist = np.linalg.norm(w / lim, axis=1) * lim  # scaled: no overflow at 1e300
    d = rays.directions
    dn = np.linalg.norm(d, axis=1)
    # The angle between the ray and the direction to the centre, from the cross product (its
    # sine is exact to rounding, unlike 1 - cos^2 at these tiny angles).
    sin = np.linalg.norm(np.cross(w / dist[:, None], d / dn[:, None]), axis=1)
    toward = (w * d).sum(axis=1) > 0
    reaches = rays.t_max * dn >= dist - R
    bad = (dist > lim) & toward & (sin <= R / dist * (1 + 1e-9) + 1e-15) & reaches
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"origins[{i}]: {name}: the ray meets the scene about {dist[i] / R:.3g} scene "
            f"radii from its origin, beyond 2^{int(np.log2(max_radii))}: {why} there resolves "
            f"less than {'2^-18' if why == 'a double t' else '2^-14'} of the scene's size; "
            "give the ray an origin nearer the scene")


def core_tracer_args(scene: Scene, levels: np.ndarray) -> dict[str, Any]:
    """Keyword arguments of the C++ tracers that read a scene: the scene's one ``SceneData``
    (``Scene.core``, shared, kept alive by the tracer) and this tracer's (F,) levels."""
    return {"scene": scene.core, "N": levels}


def micro_triangle_count(levels: np.ndarray) -> int:
    """Micro-triangles represented at these per-face levels (sum of N^2)."""
    return int(np.sum(levels.astype(np.int64) ** 2))


def core_hits(r: dict[str, Any], counters: tuple[str, ...], stats: tuple[str, ...]) -> Hits:
    """Hits from a C++ tracer's result dict, with the named per-ray counters and totals (ints,
    or floats for shares)."""
    return Hits(t=r["t"], prim=r["prim"], bary=r["bary"], normal=r["normal"],
                counters={k: r[k] for k in counters}, stats={k: r[k] for k in stats})


def require_scene(method: str, scene: Any) -> Scene:
    """``scene`` if it is a Scene, else a ValueError naming what was passed."""
    if not isinstance(scene, Scene):
        raise ValueError(f"{method}.prepare: scene must be a dispbench Scene (db.scene(...) or "
                         f"db.Scene(...)), got {type(scene).__name__}")
    return scene


def check_threads(threads: Any) -> int:
    """Validate a thread count; 0 means all cores."""
    try:
        t = check_int("threads", threads, 0, MAX_THREADS)
    except ValueError:
        raise ValueError(f"threads: must be an integer in [0, {MAX_THREADS}] (0 = all cores), "
                         f"got {threads!r}") from None
    return t or (os.cpu_count() or 1)
