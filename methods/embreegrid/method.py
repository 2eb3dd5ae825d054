"""``embreegrid``: the level-N micro-surface as native Embree 3 grid primitives
(``RTC_GEOMETRY_TYPE_GRID``, Embree's compressed grids), built and traced from C++
(methods/embreegrid/embree_grid.hpp).

Each base triangle's level-N triangular grid is covered exactly by a few rectangular Embree
grids (a rectangle and two half-size triangles, recursively, down to collapsed 2x2-quad leaves)
whose quads split along the same diagonal as our cells, so every Embree grid triangle is one of
``pretess``'s micro-triangles with the same float32 corners (the mapping and why it is exact:
embree_grid.hpp). Hits map back from (grid, u, v) to the micro-triangle id, then as for
``embree``: with ``refine_t`` (the default) t is recomputed in double on that micro-triangle.

Memory (``memory_bytes``): Embree's measured allocations (its copy of the grid vertices and the
grid records, its grid BVH), plus our per-grid mapping records (24 B a grid) and the face
offsets. Grids do not share vertices, so a face stores about N^2 / 2 + O(N log N) points.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ...datasets import Scene
from ..embree.native import NativeEmbreeMethod, describe, load_extension

_EXT, _REASON = load_extension(__package__, "_embreegrid")


class EmbreeGrid(NativeEmbreeMethod):
    """The level-N micro-surface as native Embree 3 grid primitives."""

    name: ClassVar[str] = "embreegrid"
    crossover_role: ClassVar[str | None] = "baseline"
    leak_benchmark: ClassVar[bool] = True
    description: ClassVar[str] = describe(
        "the level-N micro-surface as native Embree 3 grid primitives (compressed grids)",
        _EXT, _REASON)
    _ext: ClassVar[Any] = _EXT
    available: ClassVar[bool] = _EXT is not None
    unavailable_reason: ClassVar[str] = _REASON
    _tracer_class: ClassVar[str] = "EmbreeGridTracer"
    _refines: ClassVar[bool] = True
    params: ClassVar[dict[str, str]] = {
        **NativeEmbreeMethod.common_params,
        "refine_t": "recompute each hit in double on the micro-triangle Embree names (bool; "
                    "False keeps Embree's float32 t and normal)",
    }
    bad_params: ClassVar[tuple[dict[str, Any], ...]] = (
        *NativeEmbreeMethod.bad_params, {"refine_t": "yes"})
    direct_agreement: ClassVar[dict[str, Any]] = {
        "direct_params": None, "hit_agreement": 0.999, "t_rel_p99": 2e-6}

    def _own_build_bytes(self, levels: np.ndarray, scene: Scene) -> int:
        # Our per-grid records (at most 2N - 1 grids a face) and face offsets, their sizes
        # from the binding.
        ext = self._ext
        return (int(np.sum(2 * levels.astype(np.int64))) * int(ext.GRID_RECORD_BYTES)
                + int(ext.OFFSET_BYTES) * (len(levels) + 1))

    def _build_extra(self) -> dict[str, Any]:
        return {"grids": int(self._tracer.grids()),
                "grid_vertices": int(self._tracer.grid_vertices())}
