"""``pretess``: pre-tessellate the level-N micro-surface, then trace it with Embree (embreex).

The micro-surface comes from ``methods/core/include/dispbench/tessellate.hpp``, which builds
every point with the same ``grid_point`` as ``direct``, so both intersect one surface (here
rounded to float32, as Embree takes it). Grid points shared by neighbouring base triangles are
welded. Embree's hits (micro-triangle id, u, v) are mapped back to (base triangle, base
barycentrics) in C++: face f's micro-triangles are contiguous and the local index alone names
the cell, so no per-triangle mapping array is stored.

Memory accounting (``memory_bytes``). embreex copies the arrays it is given into Embree-owned
buffers (16 B per vertex: x, y, z and a pad; 12 B per triangle), so our own numpy copies are
dropped once the scene is built. Held afterwards: those Embree buffers, Embree's BVH, and the
mapping arrays (``face_offset`` int64 and the per-face levels int32, F + 1 and F entries).
Embree does not report its BVH size, so the BVH share is an estimate: ``BVH_BYTES_PER_TRI``
bytes per micro-triangle, measured on this machine (2 cores, AVX-512, Embree 4.4 via embreex
4.4.0) as the growth of the process's resident set from just after ``TriangleMesh`` (buffers
copied, our arrays freed) to just after the forced build, in a fresh process per size, on the
icosphere, three repeats each: 72.5-72.7 B/tri at 0.33 M, 63.3-64.9 B/tri at 1.3 M and
64.7 B/tri at 5.2 M triangles (Embree's buffers added 20-22 B/tri on top, as computed above).
The constant takes the largest (73 B/tri), so the estimate errs high on big scenes by about
13 %. The script is ``harness/measure_bvh.py``.

Memory guard. Before anything is allocated, ``estimate_bytes`` predicts the PEAK of ``prepare``
(our tessellation arrays, 12 B per vertex + 12 B per triangle, live while embreex copies them,
plus Embree's buffers, plus the BVH builder's peak): ``PEAK_BYTES_PER_TRI`` per micro-triangle
(the peak RSS of the runs above was 115.6-125.9 B/tri over the RSS before tessellating), plus
28 B per vertex of an upper bound on the vertex count (a margin for meshes with more vertices
per triangle than a welded fine grid's 0.5, e.g. unwelded level changes). It refuses with
``PretessMemoryError`` when that exceeds the available memory (``MemAvailable`` of
/proc/meminfo). It reads only the (F,) levels, so it is O(F) and allocates nothing else.

Rays and the interval. embreex's ``run`` takes no per-ray tnear (it sets tnear = 0) but does
take per-ray tfar (``dists``); so each ray is traced from o + s d with s a little before t_min,
over [0, t_max - s] reaching a little past t_max (``embree_ray`` in tessellate.hpp: 2^-17 of the
span plus the origin's magnitude, far above float32 rounding), and HitMapper keeps a hit only if
its double t lies in the closed interval [t_min, t_max]. With ``refine_t`` (the default) that t
is recomputed in double on the micro-triangle Embree names (``micro_hit``), so it is direct's t
bit for bit on the same triangle; without it, t = s + Embree's float32 t. A hit before t_min is
retraced from t_min, then from a little further on (at most RETRACE_ROUNDS rounds; the rays
that still end before t_min are dropped and counted in ``stats``).

Threads. embreex's ``run`` traces on the calling thread and releases the GIL, so ``threads``
Python threads trace chunks of the rays concurrently. Embree's own BVH build uses its internal
(TBB) threads: all cores, whatever ``threads`` says.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any, ClassVar

import embreex.mesh_construction as _emc
import embreex.rtcore_scene as _ers
import numpy as np

from ...datasets import Rays, Scene
from ..base import BuildStats, Hits, LevelMethod, core_tracer_args
from . import _pretess

# Embree's buffers as embreex fills them (its Vertex struct is x, y, z, r floats).
EMBREE_VERTEX_BYTES = 16
EMBREE_TRIANGLE_BYTES = 12
# Measured BVH bytes per micro-triangle (see the module docstring): the largest of the sizes.
BVH_BYTES_PER_TRI = 73
# Measured peak of prepare() per micro-triangle over the process's resident set before it
# (tessellation arrays + Embree's copy + BVH build): 115.6-125.9 B/tri; rounded up for safety.
PEAK_BYTES_PER_TRI = 140
# Rays per embreex call at most: large enough to amortise the call, small enough to balance
# threads; a smaller ray set is split evenly so that every thread gets work.
CHUNK_RAYS = 16384
# Embree's tfar reaches this fraction of (t span + origin magnitude / |d|) past t_max:
# 64 float32 ulps, far above the rounding of Embree's float32 t.
TFAR_MARGIN = 2.0 ** -17
# Rounds of retracing the rays whose first Embree hit lies before t_min in double.
RETRACE_ROUNDS = 4


def _reach(o: np.ndarray, d: np.ndarray, t: Any) -> np.ndarray:
    """|o + t d|_inf / |d| per ray: the float32 rounding of a point there, in units of t."""
    p = o + np.asarray(t, np.float64).reshape(-1, 1) * d
    return np.abs(p).max(axis=1) / np.maximum(np.linalg.norm(d, axis=1), 1e-300)


class PretessMemoryError(MemoryError):
    """A pretess configuration would not fit in the available memory."""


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
    return tris * PEAK_BYTES_PER_TRI + verts * (12 + EMBREE_VERTEX_BYTES)


def available_bytes() -> int:
    """Memory available to a new allocation: MemAvailable, else free physical pages."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))


def check_memory(levels: np.ndarray, num_vertices: int, available: int | None = None) -> int:
    """Raise ``PretessMemoryError`` if the configuration's estimate exceeds ``available``."""
    need = estimate_bytes(levels, num_vertices)
    have = available_bytes() if available is None else int(available)
    if need > have:
        tris, _ = micro_counts(levels, num_vertices)
        raise PretessMemoryError(
            f"pretess: {tris:,} micro-triangles need an estimated {need / 2**30:.2f} GiB "
            f"({need:,} bytes) but only {have / 2**30:.2f} GiB ({have:,} bytes) is available; "
            "lower N, or use method 'direct', which stores no micro-triangles"
        )
    return need


class Pretess(LevelMethod):
    """Tessellates the level-N micro-surface once and traces it with Embree."""

    name: ClassVar[str] = "pretess"
    description: ClassVar[str] = (
        "pre-tessellated level-N micro-surface (welded), traced by Embree via embreex"
    )
    smoke_params: ClassVar[dict[str, Any]] = {"N": 4}
    # Embree is float32 (measured on the kit's rays: hit/miss 1.0, t p99 2.3e-7).
    direct_agreement: ClassVar[dict[str, Any]] = {
        "direct_params": None, "hit_agreement": 0.999, "t_rel_p99": 2e-6}

    params: ClassVar[dict[str, str]] = {
        **LevelMethod.params,
        "refine_t": "recompute each hit in double on the micro-triangle Embree names (bool; "
                    "False keeps Embree's float32 t, u, v and normal)",
    }

    def __init__(self, N: Any = 16, threads: int = 0, refine_t: Any = True,
                 **unknown: Any) -> None:
        super().__init__(N=N, threads=threads, **unknown)
        if not isinstance(refine_t, (bool, np.bool_)):
            raise ValueError(f"refine_t: must be a bool, got {refine_t!r}")
        self.refine_t = bool(refine_t)
        self._embree: Any = None
        self._face_offset: np.ndarray | None = None
        self._mapper: Any = None
        self._levels: np.ndarray | None = None
        self._num_vertices = 0
        self._num_triangles = 0

    def prepare(self, scene: Scene) -> BuildStats:
        """Tessellate, build the Embree scene and force its BVH build (all timed here)."""
        t0 = time.perf_counter()
        levels = self.levels(scene)
        need = check_memory(levels, len(scene.vertices))
        tess = _pretess.tessellate(
            **core_tracer_args(scene, levels),
            threads=self.threads,
        )
        t_tess = time.perf_counter()
        vertices, indices = tess.pop("vertices"), tess.pop("indices")
        # The robust flag (embreex's default, set explicitly): without it, 1,264 of the 5,292
        # rays from the centre through the vertices of the level-23 icosphere miss; with it, 24
        # still do (Embree's test is not watertight at vertices; harness/tools/
        # embree_leak_repro.py shows one standalone).
        embree = _ers.EmbreeScene(robust=True)
        _emc.TriangleMesh(embree, vertices, indices)
        self._num_vertices, self._num_triangles = len(vertices), len(indices)
        # Embree now holds its own copies.
        del vertices, indices
        t_mesh = time.perf_counter()
        # Embree builds the BVH lazily on the first query: force it here, with one ray.
        embree.run(np.zeros((1, 3), np.float32), np.array([[0.0, 0.0, 1.0]], np.float32))
        t_end = time.perf_counter()
        self._embree = embree
        self._face_offset = np.ascontiguousarray(tess["face_offset"], np.int64)
        self._mapper = _pretess.HitMapper(**core_tracer_args(scene, levels),
                                          face_offset=self._face_offset)
        self._levels = levels
        self.scene = scene
        return BuildStats(
            t_end - t0, self.memory_bytes(), self._num_triangles,
            extra={
                "tessellate_s": t_tess - t0, "embree_mesh_s": t_mesh - t_tess,
                "bvh_build_s": t_end - t_mesh, "micro_vertices": self._num_vertices,
                "estimated_peak_bytes": need,
            },
        )

    def _trace(self, rays: Rays) -> Hits:
        assert self._embree is not None and self._mapper is not None
        t0 = np.ascontiguousarray(rays.t_min, np.float64)
        bad = np.flatnonzero(~np.isfinite(t0))
        if bad.size:
            raise ValueError(
                f"t_min: pretess needs a finite t_min (it moves the origin there), ray {bad[0]} "
                f"has {t0[bad[0]]}"
            )
        o, d, t1 = rays.origins, rays.directions, np.ascontiguousarray(rays.t_max, np.float64)
        # Start a little before t_min, so that a hit at exactly t_min (closed interval) is not
        # lost to float32 rounding; the double check drops what lies before t_min.
        r = self._first_hits(o, d, t0, t0, t1, back_off=True)
        retraced = dropped = 0
        below = np.flatnonzero(r["below"])
        # Hits the double triangle puts before t_min: retrace from a little further on.
        for k in range(RETRACE_ROUNDS):
            if below.size == 0:
                break
            retraced += int(below.size)
            ob, db_ = o[below], d[below]
            skip = 0.0 if k == 0 else \
                2.0 ** (k - 21) * (np.abs(t0[below]) + _reach(ob, db_, t0[below]))
            rb = self._first_hits(ob, db_, t0[below] + skip, t0[below], t1[below])
            for key in ("t", "prim", "bary", "normal"):
                r[key][below] = rb[key]
            below = below[rb["below"] != 0]
        dropped = int(below.size)
        return Hits(t=r["t"], prim=r["prim"], bary=r["bary"], normal=r["normal"],
                    stats={"retraced": retraced, "dropped_below_t_min": dropped,
                           "degenerate": int(r["degenerate"])})

    def _first_hits(self, o: np.ndarray, d: np.ndarray, start: np.ndarray, t_min: np.ndarray,
                    t_max: np.ndarray, back_off: bool = False) -> dict[str, Any]:
        """Embree's first hit of each ray from o + start d (from a little before it with
        ``back_off``) out to a little beyond t_max (``embree_ray`` in tessellate.hpp), mapped
        by HitMapper, which keeps it only inside [t_min, t_max]."""
        r = _pretess.embree_rays(o, d, np.ascontiguousarray(start, np.float64), t_max,
                                 TFAR_MARGIN, back_off, self.threads)
        n = len(start)
        prim = np.empty(n, np.int32)
        if self.refine_t:
            self._run_chunks(r["origins"], r["directions"], r["tfar"], prim)
            e32 = np.empty(0, np.float32)
            return self._mapper.map(prim, o, d, t_min, t_max, self.threads, e32, e32, e32, e32,
                                    np.empty(0))
        u, v, ng = np.empty(n, np.float32), np.empty(n, np.float32), np.empty((n, 3), np.float32)
        self._run_chunks(r["origins"], r["directions"], r["tfar"], prim, (u, v, ng))
        return self._mapper.map(prim, o, d, t_min, t_max, self.threads, u, v, ng, r["tfar"],
                                r["start"])

    def _run_chunks(self, o32: np.ndarray, d32: np.ndarray, tfar: np.ndarray,
                    prim: np.ndarray, uvn: tuple[np.ndarray, ...] | None = None) -> None:
        """embreex over ``threads`` Python threads; each takes the next chunk of rays.
        Writes primID into ``prim``, the hit distance into ``tfar`` and, if given, u, v and
        Ng into ``uvn``."""
        n = len(tfar)
        chunk = max(1, min(CHUNK_RAYS, -(-n // self.threads)))
        starts = list(range(0, n, chunk))
        lock = threading.Lock()
        cursor = [0]
        errors: list[BaseException] = []

        def worker() -> None:
            try:
                take_chunks()
            except BaseException as exc:  # re-raised on the calling thread below
                errors.append(exc)

        def take_chunks() -> None:
            while True:
                with lock:
                    if cursor[0] >= len(starts):
                        return
                    s = starts[cursor[0]]
                    cursor[0] += 1
                e = min(n, s + chunk)
                # embreex writes the hit distances into the dists array it is given (tfar[s:e]).
                r = self._embree.run(o32[s:e], d32[s:e], dists=tfar[s:e], output=True)
                prim[s:e] = r["primID"]
                if uvn is not None:
                    uvn[0][s:e], uvn[1][s:e], uvn[2][s:e] = r["u"], r["v"], r["Ng"]

        nt = max(1, min(self.threads, len(starts)))
        pool = [threading.Thread(target=worker) for _ in range(nt - 1)]
        for th in pool:
            th.start()
        worker()
        for th in pool:
            th.join()
        if errors:
            raise errors[0]

    def config(self) -> dict[str, Any]:
        return {**super().config(), "refine_t": self.refine_t}

    def memory_bytes(self) -> int:
        """Embree's vertex and index buffers + the BVH estimate + the mapping arrays."""
        if self._embree is None:
            return 0
        assert self._face_offset is not None and self._levels is not None
        return int(
            self._num_vertices * EMBREE_VERTEX_BYTES
            + self._num_triangles * (EMBREE_TRIANGLE_BYTES + BVH_BYTES_PER_TRI)
            + self._face_offset.nbytes + self._levels.nbytes + self._mapper.memory_bytes()
        )
