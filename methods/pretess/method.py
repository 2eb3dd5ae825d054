"""``pretess``: pre-tessellate the level-N micro-surface, then trace it with Embree (embreex).

The micro-surface comes from ``methods/core/include/dispbench/tessellate.hpp``, which builds
every point with the same ``grid_point`` as ``direct``, so both intersect one surface (here
rounded to float32, as Embree takes it). Grid points shared by neighbouring base triangles are
welded.

The float32 frame. Embree's image of the micro-surface is taken in a frame centred on the
micro-surface's bounding box and scaled by a power of two (exact) to a half-extent in [0.5, 1),
so the image is rounded to 2^-24 of the scene's size at any scale and position (scenes of size
1e-19 or 1e15, or far from the world origin). Each ray's origin is moved along the ray to just
before that box (one rounding of the exact o + s d, by fma), so that Embree's float32 origin is
near the scene however far the double origin is (1e10, 1e15); Embree's t is a length in the
frame and is mapped back to the ray's t in double, t = s + scale t_embree / |d|. A scene whose
float32 image merges two distinct corners of a micro-triangle (it spans more float32 ulps of its
own size than the image resolves) is refused at ``prepare`` with a ValueError.

Trace and refinement (docs/timing.md). The trace answers in base-triangle terms from Embree's
hit alone: the micro-triangle id names the base face and the cell (face f's micro-triangles
are contiguous, in rows of the grid index: ``cell_of_local``), Embree's (u, v) weight the
cell's grid counts into base barycentrics, the unit normal is Embree's Ng normalised, t is
Embree's float32 t mapped back in double; this decode is arithmetic on the grid index (no
displacement evaluation), in C++ with the GIL released, per embreex chunk. With ``refine_t``
(the default) an optional precision step follows: each hit is recomputed in double on the
micro-triangle Embree named, from the stored double points of the tessellation (grid_point's S,
24 B per vertex, counted in ``memory_bytes``; no displacement evaluation), with the watertight
test's arithmetic, so t and the normal are ``direct``'s bit for bit on the same triangle. Its
wall time is reported as ``Hits.stats["refine_s"]``; the harness records it in its own column
and excludes it from the trace time (docs/timing.md), so speed tables compare traversal with
traversal while accuracy and agreement tables see the exact t.

Memory accounting (``memory_bytes``). embreex copies the arrays it is given into Embree-owned
buffers (16 B per vertex: x, y, z and a pad; 12 B per triangle), so our own numpy copies are
dropped once the scene is built. Held afterwards: those Embree buffers, Embree's BVH, the
mapping arrays (``face_offset`` int64 and the per-face levels int32, F + 1 and F entries) and,
with ``refine_t``, the double points and the vertex layout (``BuildStats.extra["refine_bytes"]``).
Embree does not report its BVH size, so the BVH share is an estimate: ``BVH_BYTES_PER_TRI``
bytes per micro-triangle, measured on this machine (2 cores, AVX-512, Embree 4.4 via embreex
4.4.0) as the growth of the process's resident set from just after ``TriangleMesh`` (buffers
copied, our arrays freed) to just after the forced build, in a fresh process per size, on the
icosphere, three repeats each: 72.5-72.7 B/tri at 0.33 M, 63.3-64.9 B/tri at 1.3 M and
64.7 B/tri at 5.2 M triangles (Embree's buffers added 20-22 B/tri on top, as computed above).
The constant takes the largest (73 B/tri), so the estimate errs high on big scenes by about
13 %. The script is ``harness/measure_bvh.py``.

Memory guard. Before anything is allocated, ``estimate_bytes`` predicts the PEAK of ``prepare``
(the tessellation, its double points 24 B per vertex and float32 image 12 B per vertex plus
12 B per triangle, live while embreex copies them, plus Embree's buffers, plus the BVH
builder's peak): ``PEAK_BYTES_PER_TRI`` per micro-triangle (the peak RSS of the runs above was
115.6-125.9 B/tri over the RSS before tessellating), plus 52 B per vertex of an upper bound on
the vertex count. It refuses with ``PretessMemoryError`` when that exceeds the available memory
(``MemAvailable`` of /proc/meminfo). It reads only the (F,) levels, so it is O(F) and allocates
nothing else.

Rays and the interval. embreex's ``run`` takes no per-ray tnear (it sets tnear = 0) but does
take per-ray tfar (``dists``); so each ray is traced from o + s d, s the later of the box entry
and a little before t_min, over [0, tfar] reaching a little past t_max or the box's exit
(``embree_ray`` in tessellate.hpp: 2^-17 frame units, far above float32 rounding), and a hit
is kept only if its double t lies in the closed interval [t_min, t_max]. A hit before t_min is
retraced from t_min, then from a little further on (at most RETRACE_ROUNDS rounds; the rays
that still end before t_min are dropped and counted in ``stats``).

Threads. embreex's ``run`` traces on the calling thread and releases the GIL, so ``threads``
Python threads trace chunks of the rays concurrently, each decoding its own chunk. Embree's own
BVH build uses its internal (TBB) threads: all cores, whatever ``threads`` says.
"""

from __future__ import annotations

import threading
import time
from typing import Any, ClassVar

import embreex.mesh_construction as _emc
import embreex.rtcore_scene as _ers
import numpy as np

from ...datasets import Rays, Scene
from ..base import BuildStats, Hits, LevelMethod, core_tracer_args
from ..memory import InsufficientMemoryError, available_bytes, guard
from . import _pretess

# Embree's buffers as embreex fills them (its Vertex struct is x, y, z, r floats).
EMBREE_VERTEX_BYTES = 16
EMBREE_TRIANGLE_BYTES = 12
# Measured BVH bytes per micro-triangle (see the module docstring): the largest of the sizes.
BVH_BYTES_PER_TRI = 73
# Measured peak of prepare() per micro-triangle over the process's resident set before it
# (tessellation arrays + Embree's copy + BVH build): 115.6-125.9 B/tri; rounded up for safety.
PEAK_BYTES_PER_TRI = 140
# Per vertex of the bound: the double points (24 B, kept with refine_t), the float32 image
# (12 B) and Embree's vertex buffer (16 B).
PEAK_BYTES_PER_VERTEX = 24 + 12 + EMBREE_VERTEX_BYTES
# Bytes per welded vertex that refine_t keeps (the double points).
REFINE_BYTES_PER_VERTEX = 24
# Rays per chunk (C++ conversion, embreex call, C++ decode) at most. Measured (1 thread, CPU
# time, 65,536 random rays on the icosphere and bumpy at N = 64, each call warmed): 2,048-ray
# chunks cost 4 % more than 8,192, and 16,384 or 32,768 about 1 % less; the calls and Python
# around each chunk (about 20 us) and, with 2 threads, the hand-overs of the GIL between
# chunks do cost. 32,768 was tried and dropped: a single chunk of 25,600 rays (the icosphere's
# 160x160 primary rays at N = 16) then cost 35 % more CPU time (243 against 179 ns a ray), a
# slowdown not seen with 16,384-ray chunks nor explained by the parts' own timings. A smaller
# ray set is split evenly so that every thread gets work.
CHUNK_RAYS = 16384
# Embree's tfar reaches this many frame units (the scene's half-extent is 0.5 to 1) past
# t_max, scaled by the origin's size in the frame: 2^7 float32 ulps, far above the rounding of
# Embree's float32 t; the back-off before t_min is the same.
TFAR_MARGIN = 2.0 ** -17
# Rounds of retracing the rays whose first Embree hit lies before t_min in double.
RETRACE_ROUNDS = 4


class PretessMemoryError(InsufficientMemoryError):
    """A pretess configuration would not fit in the available memory (the shared guard's
    error, methods/memory.py, under the name pretess has always raised)."""


def micro_counts(levels: np.ndarray, num_vertices: int) -> tuple[int, int]:
    """(micro-triangles, an upper bound on welded vertices) of per-face levels; O(F), no
    allocation proportional to the micro-surface."""
    n = levels.astype(np.int64)
    tris = int(np.sum(n * n))
    # Every face's edge points counted as if unshared: an upper bound.
    verts = int(num_vertices + np.sum(3 * (n - 1) + (n - 1) * (n - 2) // 2))
    return tris, verts


def estimate_bytes(levels: np.ndarray, num_vertices: int) -> int:
    """Predicted peak bytes of ``Pretess.prepare`` for these per-face levels."""
    tris, verts = micro_counts(levels, num_vertices)
    return tris * PEAK_BYTES_PER_TRI + verts * PEAK_BYTES_PER_VERTEX


def check_memory(levels: np.ndarray, num_vertices: int, available: int | None = None) -> int:
    """Raise ``PretessMemoryError`` if the configuration's estimate exceeds ``available``."""
    tris, _ = micro_counts(levels, num_vertices)
    return guard(estimate_bytes(levels, num_vertices),
                 f"pretess: {tris:,} micro-triangles (welded, with Embree's BVH)",
                 "lower N, or use method 'direct', which stores no micro-triangles",
                 available=available_bytes() if available is None else available,
                 error=PretessMemoryError)


class _Out:
    """The output rows of one trace pass (Hits arrays, Embree's micro id, the below flag)."""

    def __init__(self, n: int) -> None:
        # One allocation for all six (views at aligned offsets, the doubles first): a fresh
        # buffer's first touch (page faults) was a quarter of the decode's time with six
        # (pretess_overhead's breakdown); one large block is faulted in fewer, larger pages.
        buf = np.empty(57 * n, np.uint8)
        self.t = buf[: 8 * n].view(np.float64)
        self.bary = buf[8 * n: 24 * n].view(np.float64).reshape(n, 2)
        self.normal = buf[24 * n: 48 * n].view(np.float64).reshape(n, 3)
        self.prim = buf[48 * n: 52 * n].view(np.int32)
        self.micro = buf[52 * n: 56 * n].view(np.int32)
        self.below = buf[56 * n:]

    def put(self, rows: np.ndarray, other: _Out) -> None:
        for key in ("t", "prim", "bary", "normal", "micro", "below"):
            getattr(self, key)[rows] = getattr(other, key)


class Pretess(LevelMethod):
    """Tessellates the level-N micro-surface once and traces it with Embree."""

    name: ClassVar[str] = "pretess"
    plot_style: ClassVar[dict[str, Any]] = {
        "color": "#d62728", "marker": "s", "ms": 4.0, "lw": 1.4, "alpha": 1.0, "zorder": 3}
    crossover_role: ClassVar[str | None] = "baseline"
    leak_benchmark: ClassVar[bool] = True
    # Its memory model on a welded grid (about half a vertex per triangle): Embree's vertex
    # and index buffers plus its BVH estimate.
    bytes_per_micro_triangle: ClassVar[float | None] = (
        0.5 * EMBREE_VERTEX_BYTES + EMBREE_TRIANGLE_BYTES + BVH_BYTES_PER_TRI)
    description: ClassVar[str] = (
        "pre-tessellated level-N micro-surface (welded), traced by Embree via embreex"
    )
    smoke_params: ClassVar[dict[str, Any]] = {"N": 4}
    # A trace keeps only per-call state (its chunks, rays and outputs), and embreex's run
    # releases the GIL and may be called from several threads: traces need not take turns.
    concurrent_trace: ClassVar[bool] = True
    # Embree is float32 (measured on the kit's rays: hit/miss 1.0, t p99 2.3e-7).
    direct_agreement: ClassVar[dict[str, Any]] = {
        "direct_params": None, "hit_agreement": 0.999, "t_rel_p99": 2e-6}

    params: ClassVar[dict[str, str]] = {
        **LevelMethod.params,
        "refine_t": "recompute each hit in double on the stored micro-triangle Embree names, "
                    "timed apart as stats['refine_s'] (bool; False keeps Embree's float32 t, "
                    "u, v and normal and stores no double points)",
    }

    def __init__(self, N: Any = 16, threads: int = 0, refine_t: Any = True,
                 **unknown: Any) -> None:
        super().__init__(N=N, threads=threads, **unknown)
        if not isinstance(refine_t, (bool, np.bool_)):
            raise ValueError(f"refine_t: must be a bool, got {refine_t!r}")
        self.refine_t = bool(refine_t)
        self._embree: Any = None
        self._core: Any = None
        self._levels: np.ndarray | None = None
        self._scale = 1.0

    def prepare(self, scene: Scene) -> BuildStats:
        """Tessellate, build the Embree scene and force its BVH build (all timed here)."""
        t0 = time.perf_counter()
        levels = self.levels(scene)
        need = check_memory(levels, len(scene.vertices))
        core = _pretess.Core(**core_tracer_args(scene, levels), keep_points=self.refine_t,
                             threads=self.threads)
        t_tess = time.perf_counter()
        mesh = core.take_mesh()
        # The robust flag (embreex's default, set explicitly): without it, 1,264 of the 5,292
        # rays from the centre through the vertices of the level-23 icosphere miss; with it, 24
        # still do (Embree's test is not watertight at vertices; harness/tools/
        # embree_leak_repro.py shows one standalone).
        embree = _ers.EmbreeScene(robust=True)
        _emc.TriangleMesh(embree, mesh["vertices"], mesh["indices"])
        # Embree now holds its own copies.
        del mesh
        t_mesh = time.perf_counter()
        # Embree builds the BVH lazily on the first query: force it here, with one ray.
        embree.run(np.zeros((1, 3), np.float32), np.array([[0.0, 0.0, 1.0]], np.float32))
        t_end = time.perf_counter()
        self._embree, self._core, self._levels = embree, core, levels
        self._scale = float(core.frame()["scale"])
        self.scene = scene
        return BuildStats(
            t_end - t0, self.memory_bytes(), int(core.num_triangles),
            extra={
                "tessellate_s": t_tess - t0, "embree_mesh_s": t_mesh - t_tess,
                "bvh_build_s": t_end - t_mesh, "micro_vertices": int(core.num_vertices),
                "estimated_peak_bytes": need, "refine_bytes": int(core.refine_bytes()),
            },
        )

    def _trace(self, rays: Rays) -> Hits:
        assert self._embree is not None and self._core is not None
        t0 = np.ascontiguousarray(rays.t_min, np.float64)
        bad = np.flatnonzero(~np.isfinite(t0))
        if bad.size:
            raise ValueError(
                f"t_min: pretess needs a finite t_min (it moves the origin there), ray {bad[0]} "
                f"has {t0[bad[0]]}"
            )
        o, d, t1 = rays.origins, rays.directions, np.ascontiguousarray(rays.t_max, np.float64)
        counts = {"retraced": 0, "dropped_below_t_min": 0, "degenerate": 0}
        r = self._hits(o, d, t0, t1, counts)
        stats: dict[str, Any] = dict(counts)
        if self.refine_t:
            # The optional precision step, timed apart (docs/timing.md).
            t_ref = time.perf_counter()
            counts2 = {"retraced": 0, "dropped_below_t_min": 0, "degenerate": 0}
            self._refine(o, d, t0, t1, r, counts2)
            stats["refine_s"] = time.perf_counter() - t_ref
            stats["refine_retraced"] = counts2["retraced"]
            stats["dropped_below_t_min"] += counts2["dropped_below_t_min"]
            stats["degenerate"] += counts2["degenerate"]
        return Hits(t=r.t, prim=r.prim, bary=r.bary, normal=r.normal, stats=stats)

    def _refine(self, o: np.ndarray, d: np.ndarray, t0: np.ndarray, t1: np.ndarray, r: _Out,
                counts: dict[str, int]) -> None:
        """Recompute r's hits in double in place; hits that then lie before t_min are traced
        again from past them (and refined), at most RETRACE_ROUNDS rounds."""
        counts["degenerate"] += int(self._core.refine(r.micro, o, d, t0, t1, self.threads, r.t,
                                                      r.prim, r.bary, r.normal, r.below))
        below = np.flatnonzero(r.below)
        for k in range(RETRACE_ROUNDS):
            if below.size == 0:
                return
            counts["retraced"] += int(below.size)
            ob, db_ = o[below], d[below]
            skip = self._skip(k + 1, t0[below], db_)
            rb = self._hits(ob, db_, t0[below], t1[below], counts, start=t0[below] + skip)
            counts["degenerate"] += int(self._core.refine(
                rb.micro, ob, db_, t0[below], t1[below], self.threads, rb.t, rb.prim, rb.bary,
                rb.normal, rb.below))
            r.put(below, rb)
            below = below[rb.below != 0]
        counts["dropped_below_t_min"] += int(below.size)

    def _skip(self, k: int, t0: np.ndarray, d: np.ndarray) -> np.ndarray | float:
        """How far past t_min retrace round k starts (0 for the first): 2^(k - 21) frame
        units, and a few ulps of t_min."""
        if k == 0:
            return 0.0
        return 2.0 ** (k - 21) * (self._scale / np.linalg.norm(d, axis=1)) \
            + 2.0 ** (k - 50) * np.abs(t0)

    def _hits(self, o: np.ndarray, d: np.ndarray, t0: np.ndarray, t1: np.ndarray,
              counts: dict[str, int], start: np.ndarray | None = None) -> _Out:
        """Embree's first hits in base terms inside [t0, t1], from a little before t0 (or from
        ``start``), retracing the hits before t0 from t0 on."""
        r = self._pass(o, d, t0 if start is None else start, t0, t1, back_off=start is None)
        below = np.flatnonzero(r.below)
        for k in range(RETRACE_ROUNDS):
            if below.size == 0:
                return r
            counts["retraced"] += int(below.size)
            ob, db_ = o[below], d[below]
            rb = self._pass(ob, db_, t0[below] + self._skip(k, t0[below], db_), t0[below],
                            t1[below])
            r.put(below, rb)
            below = below[rb.below != 0]
        counts["dropped_below_t_min"] += int(below.size)
        r.below[below] = 0
        return r

    def _pass(self, o: np.ndarray, d: np.ndarray, start: np.ndarray, t_min: np.ndarray,
              t_max: np.ndarray, back_off: bool = False) -> _Out:
        """One Embree pass: chunk by chunk (so that the float32 rays and Embree's output stay
        in cache), float32 rays in the frame from o + start d (from a little before it with
        ``back_off``, C++), embreex's run, and the C++ decode into base terms; chunks are
        shared out to ``threads`` Python threads (embreex and both C++ steps release the
        GIL)."""
        n = len(start)
        start = np.ascontiguousarray(start, np.float64)
        out = _Out(n)
        chunk = max(1, min(CHUNK_RAYS, -(-n // self.threads)))
        starts = list(range(0, n, chunk))
        core, run, margin = self._core, self._embree.run, TFAR_MARGIN
        # With refinement the interval is checked on the refined (double) t instead.
        check = not self.refine_t

        def chunks(next_start: Any) -> None:
            o32, d32 = np.empty((chunk, 3), np.float32), np.empty((chunk, 3), np.float32)
            tfar, s, scale = np.empty(chunk, np.float32), np.empty(chunk), np.empty(chunk)
            while (b := next_start()) is not None:
                e = min(n, b + chunk)
                m = e - b
                if m < chunk:
                    o32, d32, tfar, s, scale = o32[:m], d32[:m], tfar[:m], s[:m], scale[:m]
                core.rays(o[b:e], d[b:e], start[b:e], t_max[b:e], margin, back_off, 1, o32,
                          d32, tfar, s, scale)
                # embreex writes the hit distances into the dists array it is given (tfar).
                h = run(o32, d32, dists=tfar, output=1)
                core.decode(b, h["primID"], h["u"], h["v"], h["Ng"], tfar, s, scale, t_min,
                            t_max, out.t, out.prim, out.bary, out.normal, out.micro, out.below,
                            check)

        nt = max(1, min(self.threads, len(starts)))
        if nt == 1:
            it = iter(starts)
            chunks(lambda: next(it, None))
            return out
        lock = threading.Lock()
        cursor = [0]
        errors: list[BaseException] = []

        def take() -> int | None:
            with lock:
                if cursor[0] >= len(starts):
                    return None
                cursor[0] += 1
                return starts[cursor[0] - 1]

        def worker() -> None:
            try:
                chunks(take)
            except BaseException as exc:  # re-raised on the calling thread below
                errors.append(exc)

        pool = [threading.Thread(target=worker) for _ in range(nt - 1)]
        for th in pool:
            th.start()
        worker()
        for th in pool:
            th.join()
        if errors:
            raise errors[0]
        return out

    def config(self) -> dict[str, Any]:
        return {**super().config(), "refine_t": self.refine_t}

    def memory_bytes(self) -> int:
        """Embree's vertex and index buffers + the BVH estimate + the mapping arrays (+ with
        refine_t the double points and vertex layout)."""
        if self._embree is None:
            return 0
        assert self._core is not None and self._levels is not None
        return int(
            self._core.num_vertices * EMBREE_VERTEX_BYTES
            + self._core.num_triangles * (EMBREE_TRIANGLE_BYTES + BVH_BYTES_PER_TRI)
            + self._levels.nbytes + self._core.memory_bytes()
        )
