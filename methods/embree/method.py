"""``embree``: pretess's welded level-N micro-surface in a native Embree 3 triangle geometry,
built and traced from C++ (methods/embree/embree_tri.hpp, embree_device.hpp).

The same micro-surface as ``pretess`` (methods/core/include/dispbench/tessellate.hpp: the
points of ``direct``'s grid_point, welded, rounded to float32), handed to the system Embree 3
(``libembree-dev``) instead of embreex's Embree 4. Embree's primID is the micro-triangle id, so
hits map back to (base face, barycentrics) in C++ with nothing stored per triangle.

Precision of t (as ``pretess``'s default): with ``refine_t`` (the default) each hit's t,
barycentrics and normal are recomputed in double on the micro-triangle Embree names
(``micro_hit``), so t is ``direct``'s on the same triangle; Embree decides hit or miss and which
triangle on its float32 surface. ``refine_t=False`` keeps Embree's float32 t (converted to
double: start + tfar / |d|), its u, v and Ng. The interval rule and the retrace of hits
before t_min are pretess's (embree_device.hpp).

Memory (``memory_bytes``): Embree's own allocations as its device memory monitor counts them
(the vertex and index buffers Embree owns, its BVH and primitive arrays), plus the (F + 1)
face offsets and the shared scene; measured, not estimated. Before the build, our
tessellation arrays (12 B per welded vertex and 12 B per triangle, freed once Embree has
copied them) are checked against the available memory, and Embree's monitor refuses any
allocation beyond what remains (``EmbreeMemoryError``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ...datasets import Scene
from ..pretess.method import micro_counts
from .native import NativeEmbreeMethod, describe, load_extension

_EXT, _REASON = load_extension(__package__, "_embree")


class Embree(NativeEmbreeMethod):
    """The level-N micro-surface as native Embree 3 triangles, single rays or packets."""

    name: ClassVar[str] = "embree"
    crossover_role: ClassVar[str | None] = "baseline"
    leak_benchmark: ClassVar[bool] = True
    description: ClassVar[str] = describe(
        "pretess's level-N micro-surface (welded) as a native Embree 3 triangle geometry, "
        "traced from C++", _EXT, _REASON)
    _ext: ClassVar[Any] = _EXT
    available: ClassVar[bool] = _EXT is not None
    unavailable_reason: ClassVar[str] = _REASON
    _tracer_class: ClassVar[str] = "EmbreeTriangleTracer"
    _refines: ClassVar[bool] = True
    params: ClassVar[dict[str, str]] = {
        **NativeEmbreeMethod.common_params,
        "refine_t": "recompute each hit in double on the micro-triangle Embree names (bool; "
                    "False keeps Embree's float32 t, u, v and normal)",
    }
    bad_params: ClassVar[tuple[dict[str, Any], ...]] = (
        *NativeEmbreeMethod.bad_params, {"refine_t": "yes"})
    # Embree's float32 surface decides the triangle, as for pretess.
    direct_agreement: ClassVar[dict[str, Any]] = {
        "direct_params": None, "hit_agreement": 0.999, "t_rel_p99": 2e-6}

    def _own_build_bytes(self, levels: np.ndarray, scene: Scene) -> int:
        tris, verts = micro_counts(levels, len(scene.vertices))
        return 12 * tris + 12 * verts

    def _build_extra(self) -> dict[str, Any]:
        return {"micro_vertices": int(self._tracer.micro_vertices())}
