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
