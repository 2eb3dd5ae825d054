"""``hier``: the level-N micro-surface of ``direct`` traced through an implicit quadtree over
each base triangle's barycentric grid, in C++ (methods/core/include/dispbench/hier.hpp)."""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import numpy as np

from ...datasets import Scene
from ..base import BuildStats, CoreTracerMethod
from ..pretess.method import BVH_BYTES_PER_TRI, EMBREE_TRIANGLE_BYTES
from ._hier import HierTracer

# What pretess holds per micro-triangle at least (its triangle buffer and BVH, vertices left
# out): the node budget is a fraction of this, so it is a fraction of pretess's memory.
PRETESS_BYTES_PER_TRI = EMBREE_TRIANGLE_BYTES + BVH_BYTES_PER_TRI
# Widest leaf the kernel's fixed row buffers hold (kHierMaxLeaf in hier.hpp).
MAX_LEAF = 64


class Hier(CoreTracerMethod):
    """Walks a quadtree of node boxes per crossed face and tests micro-triangles in leaves."""

    name: ClassVar[str] = "hier"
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
        self._tracer: HierTracer | None = None

    # The C++ tracer class built by prepare (hierstore's keeps the grid heights).
    tracer_class: ClassVar[Any] = HierTracer

    def prepare(self, scene: Scene) -> BuildStats:
        t0 = time.perf_counter()
        self._build(scene, self.tracer_class, leaf=self.leaf,
                    max_bytes_per_tri=self.budget * PRETESS_BYTES_PER_TRI, threads=self.threads)
        layout = self._tracer.layout()
        return BuildStats(time.perf_counter() - t0, self.memory_bytes(), self._micro, extra={
            "node_bytes": self.node_bytes(),
            "max_depth": int(layout["K"].max(initial=0)),
            "max_leaf": int(layout["L"].max(initial=0)),
        })

    def node_bytes(self) -> int:
        """Bytes of the node boxes alone (the part bounded by ``budget``)."""
        return 0 if self._tracer is None else int(self._tracer.node_bytes())

    def config(self) -> dict[str, Any]:
        return {**super().config(), "leaf": self.leaf, "budget": self.budget}
