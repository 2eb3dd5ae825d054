"""``cache``: geometry caching, in C++ (methods/cache/cache.hpp and face_bvh.hpp).

The first ray that reaches a face's shell box tessellates the face at its level N into a slot
of a preallocated arena, with a small BVH over its micro-triangles; faces stay cached until
the least recently used one is evicted to make room. The budget is given in MB
(``budget_mb``, 1 MB = 10^6 bytes) or as a fraction of the bytes of the whole tessellation
(``budget_fraction``, resolved at ``prepare`` from the per-face bytes).

The caches are the state a trace writes: trace calls on one object from several Python
threads run one after the other in C++ (a mutex taken with the GIL released), each with the
whole budget, and give the hits they give one at a time.

Memory guard: every thread's arena is allocated (and zero-filled) at ``prepare``, with an
N^2 scratch per thread whatever the budget; before that, their bytes (``face_caches_peak_bytes``
of the binding) are compared with the available memory and ``InsufficientMemoryError`` (a
``MemoryError``, ``methods/memory.py``) is raised when they exceed it.
"""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

from ...datasets import Scene
from ..base import BuildStats, CoreTracerMethod
from ..memory import guard, level_text
from ._cache import CacheTracer, face_caches_peak_bytes, face_slot_bytes

MB = 1_000_000


def _positive(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
    return float(v)


class Cache(CoreTracerMethod):
    """Lazily tessellated faces in a bounded LRU cache, over direct's shell BVH."""

    name: ClassVar[str] = "cache"
    plot_style: ClassVar[dict[str, Any]] = {
        "color": "#8c564b", "marker": "D", "ms": 4.0, "lw": 1.4, "alpha": 1.0, "zorder": 3}
    # Its table and plot (harness/tables_cache.py, figures/plot_cache.py) set it beside the
    # reference method, the baseline and the other method storing nothing per micro-triangle.
    references: ClassVar[tuple[str, ...]] = ("direct", "pretess", "march")
    counter_names: ClassVar[tuple[str, ...]] = ("tessellated", "faces", "triangles")
    # With threads > 1, which per-thread cache holds a face depends on which thread took
    # which chunk of rays: "tessellated" and its kin vary between identical calls.
    deterministic_counters: ClassVar[bool] = False
    stat_names: ClassVar[tuple[str, ...]] = (
        "tessellations", "evictions", "peak_bytes", "tess_share", "tess_ns_per_tri")
    description: ClassVar[str] = (
        "geometry caching: faces tessellated on first use, LRU-evicted within a byte budget"
    )
    params: ClassVar[dict[str, str]] = {
        **CoreTracerMethod.params,
        "budget_mb": "cache budget in MB (10^6 bytes), split evenly between the threads' "
                     "caches; default 64",
        "budget_fraction": "budget as a fraction of the whole tessellation's bytes "
                           "(instead of budget_mb)",
        "keep": "keep the cached faces from one trace to the next (default False: every "
                "trace starts with an empty cache)",
        "threads": "worker threads (0 = all cores); each has its own cache of budget / threads "
                   "(trace calls from several Python threads take turns with the caches)",
    }
    # Small parameters for a quick contract check.
    smoke_params: ClassVar[dict[str, Any]] = {"N": 4, "budget_mb": 1.0, "threads": 1}

    def __init__(self, N: Any = 16, budget_mb: Any = None, budget_fraction: Any = None,
                 keep: bool = False, threads: int = 0, **unknown: Any) -> None:
        super().__init__(N=N, threads=threads, **unknown)
        if not isinstance(keep, bool):
            raise ValueError(f"keep: must be True or False, got {keep!r}")
        self.keep = keep
        if budget_mb is not None and budget_fraction is not None:
            raise ValueError("budget_mb, budget_fraction: give one of them, not both")
        self.budget_mb = None if budget_mb is None else _positive("budget_mb", budget_mb)
        self.budget_fraction = (None if budget_fraction is None
                                else _positive("budget_fraction", budget_fraction))
        if budget_mb is None and budget_fraction is None:
            self.budget_mb = 64.0
        self._tracer: CacheTracer | None = None
        self.budget_bytes = 0

    def resolve_budget(self, num_faces: int, slot_bytes: int) -> int:
        """The budget in bytes for a scene of ``num_faces`` faces of ``slot_bytes`` each."""
        if self.budget_fraction is not None:
            return int(self.budget_fraction * num_faces * slot_bytes)
        return int(self.budget_mb * MB)

    def prepare(self, scene: Scene) -> BuildStats:
        t0 = time.perf_counter()
        levels = self.levels(scene)
        if int(levels.max()) > 32767:
            raise ValueError(f"N: cache packs cell coordinates in 15 bits; level "
                             f"{int(levels.max())} > 32767")
        slot = int(face_slot_bytes(int(levels.max())))
        budget = self.resolve_budget(scene.num_faces, slot)
        which = "budget_fraction" if self.budget_fraction is not None else "budget_mb"
        faces = budget // slot
        if faces < 1:
            raise ValueError(
                f"{which}: {budget} bytes is below one face: a face at N={int(levels.max())} "
                f"needs {slot} bytes ({slot / MB:.6g} MB)")
        if faces < self.threads:
            raise ValueError(
                f"{which}: {budget} bytes holds {faces} face(s) of {slot} bytes, fewer than "
                f"threads={self.threads} (each thread has its own cache of budget / threads)")
        per_thread = min(faces // self.threads, scene.num_faces)
        guard(face_caches_peak_bytes(scene.num_faces, int(levels.max()), per_thread,
                                     self.threads),
              f"cache at {level_text(levels)} ({self.threads} thread(s) x {per_thread} face "
              f"slot(s) of {slot:,} bytes, and an N^2 scratch per thread)",
              f"lower {which} or N, or use fewer threads")
        self._build(scene, CacheTracer, threads=self.threads, slots_per_thread=per_thread,
                    keep=self.keep)
        self.budget_bytes = budget
        return BuildStats(time.perf_counter() - t0, self.memory_bytes(), self._micro,
                          extra={"budget_bytes": budget, "slot_bytes": slot,
                                 "faces_per_thread": per_thread,
                                 "arena_bytes": int(self._tracer.arena_bytes())})

    def config(self) -> dict[str, Any]:
        cfg = super().config()
        if self.budget_fraction is not None:
            cfg["budget_fraction"] = self.budget_fraction
        else:
            cfg["budget_mb"] = self.budget_mb
        if self.keep:
            cfg["keep"] = True
        return cfg
