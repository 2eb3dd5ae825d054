"""``hierstore``: ``hier``'s quadtree traversal over the level-N grid heights kept from the
build (methods/core/include/dispbench/hier.hpp, ``HierScene::store_heights``).

``hier`` evaluates a grid point's displacement where a leaf needs it, so on procedural
displacements (noise, smoothing) evaluation is most of its time. ``hierstore`` keeps what the
build computes anyway: one double per grid point (its height h; an interior point's position
is rebuilt as P + h n, grid_point's own expression) and the displaced position of each of the
3N boundary points per face (which may be snapped to a coarser neighbour's edge). The
micro-surface and the hits are bitwise ``hier``'s; the memory is about 4 B per micro-triangle
more (8 B per grid point), reported in ``memory_bytes`` and ``height_bytes``: a point on the
speed-memory plot between ``hier`` (no stored micro-geometry) and ``pretess`` (about 85 B per
micro-triangle), as displaced micro-meshes store one scalar per micro-vertex.

Memory guard: before anything is allocated, the peak of the build (the quadtree, the stored
grid and the build's transient arrays, ``Hier.estimate_bytes``) is computed from the (F,)
levels alone and ``HierStoreMemoryError`` (an ``InsufficientMemoryError``, a
``MemoryError``; ``methods/memory.py``) is raised when it exceeds the available memory
(``MemAvailable``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ...datasets import Scene
from ..base import BuildStats
from ..hier.method import Hier
from ..memory import InsufficientMemoryError, guard
from . import _hierstore

# Stored per face at level N: (N + 1)(N + 2) / 2 heights and 3N boundary points, plus two
# offsets (HierScene::height_bytes, hier_build.hpp); the sizes come from the binding.
HEIGHT_BYTES: int = int(_hierstore.HEIGHT_BYTES)
EDGE_POINT_BYTES: int = int(_hierstore.EDGE_POINT_BYTES)
OFFSET_BYTES: int = int(_hierstore.OFFSET_BYTES)


class HierStoreMemoryError(InsufficientMemoryError):
    """A hierstore configuration would not fit in the available memory."""


def height_bytes(levels: np.ndarray) -> int:
    """Bytes of the stored grid at these per-face levels; O(F), allocates nothing else."""
    n = np.asarray(levels, np.int64)
    return int(np.sum((n + 1) * (n + 2) // 2 * HEIGHT_BYTES + 3 * n * EDGE_POINT_BYTES)
               + (len(n) + 1) * OFFSET_BYTES)


def check_memory(levels: np.ndarray, available: int | None = None) -> int:
    """Raise ``HierStoreMemoryError`` if the stored grid alone exceeds ``available`` bytes
    (``HierStore.prepare`` checks the whole build's peak, ``Hier.check_memory``)."""
    return guard(height_bytes(levels), "hierstore's stored level-N grid", _HINT, available,
                 HierStoreMemoryError)


_HINT = "lower N, or use method 'hier', which stores no heights"


class HierStore(Hier):
    """``hier`` reading the level-N heights stored at build instead of evaluating them."""

    name: ClassVar[str] = "hierstore"
    plot_style: ClassVar[dict[str, Any]] = {
        "color": "#9467bd", "marker": "P", "ms": 4.5, "lw": 1.4, "alpha": 1.0, "zorder": 3}
    # Its traversal is hier's, so its counters are hier's ray by ray (all five equal on 2,000
    # rays at bumpy N = 8 and 37): the work plot draws hier's alone.
    work_counters: ClassVar[tuple[str, ...]] = ()
    description: ClassVar[str] = (
        "hier's quadtree over each face's level-N grid, with the grid heights stored at build "
        "(8 B per grid point)"
    )
    tracer_class: ClassVar[Any] = _hierstore.HierStoreTracer
    _plan_bytes: ClassVar[Any] = staticmethod(_hierstore.plan_bytes)
    _stored_what: ClassVar[str] = ", its stored grid"
    _memory_hint: ClassVar[str] = _HINT + "; or lower budget or threads"
    _memory_error: ClassVar[type[InsufficientMemoryError]] = HierStoreMemoryError

    def prepare(self, scene: Scene) -> BuildStats:
        stats = super().prepare(scene)
        stats.extra["height_bytes"] = self.height_bytes()
        return stats

    def height_bytes(self) -> int:
        """Bytes of the stored grid heights and boundary points (included in memory_bytes)."""
        return 0 if self._tracer is None else int(self._tracer.height_bytes())
