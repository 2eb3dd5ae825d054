"""``embreesubdiv``: Embree's own displacement path, natively (Embree 3): the base mesh as a
subdivision geometry with ``RTC_SUBDIVISION_MODE_PIN_ALL`` (flat patches), each edge's
tessellation level the level-N edge's, and a displacement callback that evaluates the
project's displacement spec through the data floor's C++ evaluators inside
``rtcCommitScene`` (methods/embreesubdiv/embree_subdiv.hpp).

Its micro-surface is Embree's tessellation of the displaced surface, not our level-N grid:
each triangle is split into three quads tessellated at half the edge level, about 1.5 N^2
micro-triangles a face at other points (docs/embree.md). So it is scored like ``march``,
against the dense or analytic reference, and its agreement with ``direct`` is stated against a
fine level. t and the normal are Embree's float32 ones; the hit's base barycentrics are the
projection of the hit's base point (``rtcInterpolate`` of the flat patch) on the base triangle.

Memory (``memory_bytes``): Embree's measured allocations (the base mesh buffers, its
tessellated and displaced grids and their BVH) plus the shared scene. ``N`` is at most 4,096,
Embree's largest edge level.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..embree.native import MAX_EDGE_LEVEL, NativeEmbreeMethod, describe, load_extension

_EXT, _REASON = load_extension(__package__, "_embreesubdiv")


class EmbreeSubdiv(NativeEmbreeMethod):
    """The base mesh as an Embree 3 subdivision geometry displaced at commit."""

    name: ClassVar[str] = "embreesubdiv"
    # A baseline: like pretess it builds and stores the displaced tessellation (in
    # rtcCommitScene), so its memory grows as N^2 and the crossover tables set the methods
    # storing nothing against it. Its N is another tessellation (about 1.5 N^2 micro-triangles
    # a face), which the crossover's per-N ratios compare as they are. Not in the default
    # leak benchmark, as before (harness/leaks.py's list left it out; `--method` adds it).
    crossover_role: ClassVar[str | None] = "baseline"
    description: ClassVar[str] = describe(
        "Embree's own displacement: flat (PIN_ALL) subdivision patches tessellated at the "
        "level-N edge rate and displaced by the spec in Embree's callback", _EXT, _REASON)
    _ext: ClassVar[Any] = _EXT
    available: ClassVar[bool] = _EXT is not None
    unavailable_reason: ClassVar[str] = _REASON
    _tracer_class: ClassVar[str] = "EmbreeSubdivTracer"
    _refines: ClassVar[bool] = False
    params: ClassVar[dict[str, str]] = {
        **NativeEmbreeMethod.common_params,
        "N": "detail level: N segments along each base edge (Embree's edge tessellation "
             "rate; int up to 4096, or one per face)",
    }
    bad_params: ClassVar[tuple[dict[str, Any], ...]] = (
        *NativeEmbreeMethod.bad_params, {"N": MAX_EDGE_LEVEL + 1}, {"refine_t": True})
    # Embree's own micro-surface, not the level-N one: compared with direct at a fine level,
    # as march is. Measured on the kit's rays at N = 4 against direct at N = 256: hit/miss
    # 0.995, t p99 1.6e-2 of the scene size (direct at N = 4 itself: 0.995 and 2.5e-2; the
    # chord error of a level-4 sphere); at N = 16: 1.0 and 1.1e-3.
    # Its t is Embree's float32 t (no double refinement on a surface of our own), so a ray
    # restarted at exactly its own hit's t may fall on either side (closed_interval False, as
    # march; tests/test_interval.py keeps that as a strict xfail). The barycentric and normal
    # bounds are those of a different tessellation of the same displaced surface: measured on
    # the kit's rays at N = 4 against direct at N = 256, barycentric p99 0.043 and normal p99
    # 8.9 degrees (facets of a level-4 surface against a nearly smooth one).
    direct_agreement: ClassVar[dict[str, Any]] = {
        "direct_params": {"N": 256}, "hit_agreement": 0.99, "t_rel_p99": 2.5e-2,
        "bary_p99": 5e-2, "normal_deg_p99": 12.0, "closed_interval": False}

    def __init__(self, N: Any = 16, threads: int = 0, **params: Any) -> None:
        super().__init__(N=N, threads=threads, **params)
        if not isinstance(self.N, str):  # a named level ("per-face", "screen"): at prepare
            _check_edge_level(self.N)

    def _kernel_args(self, levels: np.ndarray) -> dict[str, Any]:
        _check_edge_level(levels)
        return {}

    def _build_extra(self) -> dict[str, Any]:
        return {"displaced_points": int(self._tracer.displaced_points())}


def _check_edge_level(levels: Any) -> None:
    top = int(np.max(levels))
    if top > MAX_EDGE_LEVEL:
        raise ValueError(f"N: embreesubdiv takes levels up to {MAX_EDGE_LEVEL} (Embree's "
                         f"largest edge tessellation level), got {top}")
