"""``hier``: the level-N micro-surface of ``direct`` traced through an implicit quadtree over
each base triangle's barycentric grid, in C++ (methods/core/include/dispbench/hier.hpp)."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import numpy as np

from ...datasets import Scene
from ..base import BuildStats, CoreTracerMethod
from ..memory import InsufficientMemoryError, guard, level_text
from ..pretess.method import BVH_BYTES_PER_TRI, EMBREE_TRIANGLE_BYTES
from . import _hier

# What pretess holds per micro-triangle at least (its triangle buffer and BVH, vertices left
# out): the node budget is a fraction of this, so it is a fraction of pretess's memory.
PRETESS_BYTES_PER_TRI = EMBREE_TRIANGLE_BYTES + BVH_BYTES_PER_TRI
# Widest leaf the kernel's fixed row buffers hold (kHierMaxLeaf in hier.hpp, from the binding).
MAX_LEAF: int = _hier.MAX_LEAF


class Hier(CoreTracerMethod):
    """Walks a quadtree of node boxes per crossed face and tests micro-triangles in leaves."""

    name: ClassVar[str] = "hier"
    plot_style: ClassVar[dict[str, Any]] = {
        "color": "#ff7f0e", "marker": "v", "ms": 4.5, "lw": 1.4, "alpha": 1.0, "zorder": 3}
    # What its traversal paid for: micro-triangles intersected, stored node boxes slab-tested,
    # sub-triangles tested inside leaves on the fly.
    work_counters: ClassVar[tuple[str, ...]] = ("cells", "nodes", "subs")
    crossover_role: ClassVar[str | None] = "displaced"
    leak_benchmark: ClassVar[bool] = True
    counter_names: ClassVar[tuple[str, ...]] = ("cells", "nodes", "subs", "leaves", "faces")
    stat_names: ClassVar[tuple[str, ...]] = ("overruns",)
    description: ClassVar[str] = (
        "quadtree of exact node boxes over each face's level-N grid; "
        "micro-triangles tested in leaves only"
    )
    params: ClassVar[dict[str, str]] = {
        "N": "detail level: N^2 micro-triangles per base triangle (int, or one per face)",
        "leaf": f"leaf side in cells: the tree splits until leaves have at most this many "
                f"(int in [1, {MAX_LEAF}])",
        "budget": "node storage at most this fraction of what pretess holds at the same N "
                  "(its 85 B per micro-triangle); caps the depth, so leaves may grow "
                  "(float in (0, 1])",
        "threads": "worker threads for the build and the trace (0 = all cores)",
    }
    # Small parameters for a quick contract check.
    smoke_params: ClassVar[dict[str, Any]] = {"N": 8, "leaf": 2, "budget": 0.2, "threads": 1}

    def __init__(self, N: Any = 16, leaf: Any = 4, budget: Any = 0.01, threads: int = 0,
                 **unknown: Any) -> None:
        super().__init__(N=N, threads=threads, **unknown)
        if isinstance(leaf, (bool, np.bool_)) or not isinstance(leaf, (int, np.integer)):
            raise ValueError(f"leaf: must be an integer in [1, {MAX_LEAF}], got {leaf!r}")
        if not 1 <= int(leaf) <= MAX_LEAF:
            raise ValueError(f"leaf: must be in [1, {MAX_LEAF}], got {leaf}")
        self.leaf = int(leaf)
        if isinstance(budget, (bool, np.bool_)) or not isinstance(budget, (int, float, np.number)):
            raise ValueError(f"budget: must be a float in (0, 1], got {budget!r}")
        if not (math.isfinite(float(budget)) and 0 < float(budget) <= 1):
            raise ValueError(f"budget: must be a float in (0, 1], got {budget!r}")
        self.budget = float(budget)
        self._tracer: Any = None

    # The C++ tracer class built by prepare (hierstore's keeps the grid heights), and its
    # module's plan_bytes (the memory guard's estimate).
    tracer_class: ClassVar[Any] = _hier.HierTracer
    _plan_bytes: ClassVar[Any] = staticmethod(_hier.plan_bytes)

    def estimate_bytes(self, levels: np.ndarray) -> dict[str, int]:
        """What ``prepare`` at these (F,) levels would hold (``stored``: nodes, leaf ranges,
        per-face records and BVH, and hierstore's grid) and add at the peak of its build
        (``build``: the transient arrays of the ``threads`` largest faces), from the kernel's
        own plan; O(F), nothing proportional to N^2 allocated. ``bad_face`` >= 0 names a face
        whose leaves the budget would make wider than MAX_LEAF (prepare refuses it)."""
        r = self._plan_bytes(np.ascontiguousarray(levels, np.int32), self.leaf,
                             self.budget * PRETESS_BYTES_PER_TRI, self.threads)
        return {k: int(v) for k, v in r.items()}

    def check_memory(self, levels: np.ndarray, available: int | None = None) -> int:
        """Refuse (``InsufficientMemoryError``, a ``MemoryError``) a build whose estimated peak
        (``estimate_bytes``: stored + build) exceeds the available memory; returns it."""
        est = self.estimate_bytes(levels)
        if est["bad_face"] >= 0:
            return 0  # the kernel's plan refuses it before allocating (a ValueError)
        return guard(est["stored"] + est["build"],
                     f"{self.name} at {level_text(levels)} (leaf={self.leaf}, "
                     f"budget={self.budget:g}, threads={self.threads}: its quadtree"
                     f"{self._stored_what} and the build's peak)",
                     self._memory_hint, available, self._memory_error)

    _stored_what: ClassVar[str] = ""
    _memory_hint: ClassVar[str] = ("lower N, or lower budget (fewer quadtree levels), or use "
                                   "fewer threads (each builds one face's tree at a time)")
    _memory_error: ClassVar[type[InsufficientMemoryError]] = InsufficientMemoryError

    def prepare(self, scene: Scene) -> BuildStats:
        t0 = time.perf_counter()
        levels = self.levels(scene)
        estimate = self.check_memory(levels)
        self._build(scene, self.tracer_class, leaf=self.leaf,
                    max_bytes_per_tri=self.budget * PRETESS_BYTES_PER_TRI, threads=self.threads)
        layout = self._tracer.layout()
        return BuildStats(time.perf_counter() - t0, self.memory_bytes(), self._micro, extra={
            "node_bytes": self.node_bytes(),
            "max_depth": int(layout["K"].max(initial=0)),
            "max_leaf": int(layout["L"].max(initial=0)),
            "estimated_peak_bytes": estimate,
        })

    def node_bytes(self) -> int:
        """Bytes of the node boxes alone (the part bounded by ``budget``)."""
        return 0 if self._tracer is None else int(self._tracer.node_bytes())

    def config(self) -> dict[str, Any]:
        return {**super().config(), "leaf": self.leaf, "budget": self.budget}
