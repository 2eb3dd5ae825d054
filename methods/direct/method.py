"""``direct``: the paper's column traversal, in C++ (methods/core/include/dispbench/direct.hpp)."""

from __future__ import annotations

import time
from typing import Any, ClassVar

from ...datasets import Scene
from ..base import BuildStats, CoreTracerMethod, core_tracer_args, micro_triangle_count
from ._direct import DirectTracer


class Direct(CoreTracerMethod):
    """Walks each crossed shell's cells and intersects their micro-triangles on the fly."""

    name: ClassVar[str] = "direct"
    counter_names: ClassVar[tuple[str, ...]] = ("cells", "shells")
    stat_names: ClassVar[tuple[str, ...]] = ("overruns", "locate_fallbacks", "segment_scans")
    description: ClassVar[str] = (
        "Smits-Shirley-Stark direct column traversal: no stored micro-triangles"
    )
    smoke_params: ClassVar[dict[str, Any]] = {"N": 4}

    def __init__(self, N: Any = 16, threads: int = 0, **unknown: Any) -> None:
        super().__init__(N=N, threads=threads, **unknown)
        self._tracer: DirectTracer | None = None

    def prepare(self, scene: Scene) -> BuildStats:
        t0 = time.perf_counter()
        levels = self.levels(scene)
        self._tracer = DirectTracer(**core_tracer_args(scene, levels))
        self.scene = scene
        self._micro = micro_triangle_count(levels)
        return BuildStats(time.perf_counter() - t0, self.memory_bytes(), self._micro)
