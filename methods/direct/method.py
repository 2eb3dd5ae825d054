"""``direct``: the paper's column traversal, in C++ (methods/core/include/dispbench/direct.hpp)."""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np

from ...datasets import Scene
from ..base import BuildStats, CoreTracerMethod
from ._direct import DirectTracer


class Direct(CoreTracerMethod):
    """Walks each crossed shell's cells and intersects their micro-triangles on the fly."""

    name: ClassVar[str] = "direct"
    # Drawn wide and translucent beneath the others, so that where pretess (the same
    # micro-surface) or march (the same memory) lies on top of it, both show.
    plot_style: ClassVar[dict[str, Any]] = {
        "color": "#1f77b4", "marker": "o", "ms": 8.0, "lw": 3.2, "alpha": 0.5, "zorder": 2}
    work_counters: ClassVar[tuple[str, ...]] = ("cells",)
    crossover_role: ClassVar[str | None] = "displaced"
    leak_benchmark: ClassVar[bool] = True
    counter_names: ClassVar[tuple[str, ...]] = ("cells", "shells", "nodes")
    stat_names: ClassVar[tuple[str, ...]] = (
        "overruns", "locate_fallbacks", "segment_scans", "exact_faces")
    description: ClassVar[str] = (
        "Smits-Shirley-Stark direct column traversal: no stored micro-triangles"
    )
    smoke_params: ClassVar[dict[str, Any]] = {"N": 4}

    params: ClassVar[dict[str, str]] = {
        **CoreTracerMethod.params,
        "walk": "walk the cells of faces whose columns are convex (bool; False searches every "
                "face exactly, hull_search.hpp: same hits, for comparing the two)",
    }

    def __init__(self, N: Any = 16, threads: int = 0, walk: Any = True, **unknown: Any) -> None:
        super().__init__(N=N, threads=threads, **unknown)
        if not isinstance(walk, (bool, np.bool_)):
            raise ValueError(f"walk: must be a bool, got {walk!r}")
        self.walk = bool(walk)
        self._tracer: DirectTracer | None = None

    def prepare(self, scene: Scene) -> BuildStats:
        t0 = time.perf_counter()
        self._build(scene, DirectTracer, walk=self.walk)
        return BuildStats(time.perf_counter() - t0, self.memory_bytes(), self._micro)
