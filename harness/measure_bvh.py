"""Measure Embree's bytes per micro-triangle (the BVH share of ``Pretess.memory_bytes``,
``BVH_BYTES_PER_TRI`` in methods/pretess/method.py).

Run one size per fresh process, so that the resident set is this build's alone::

    python -m dispbench.harness.measure_bvh SUBDIVISIONS N

It tessellates the icosphere, hands the arrays to embreex, frees them, forces the BVH build and
prints resident-set growth per triangle at each stage, plus the peak (``ru_maxrss``).
"""

from __future__ import annotations

import resource
import sys
import time

import embreex.mesh_construction as emc
import embreex.rtcore_scene as ers
import numpy as np

from ..datasets.scenes import SCENES
from ..methods.pretess import _pretess


def rss_bytes() -> int:
    """Current resident set size of this process."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize()


def main(argv: list[str]) -> None:
    """Build one scene and print bytes per triangle per stage."""
    sub, N = int(argv[0]), int(argv[1])
    sc = SCENES["icosphere"](subdivisions=sub)
    levels = np.full(sc.num_faces, N, np.int32)
    r0 = rss_bytes()
    tess = _pretess.tessellate(sc.core, N=levels, threads=2)
    vertices, indices = tess.pop("vertices"), tess.pop("indices")
    nt, nv = len(indices), len(vertices)
    r1 = rss_bytes()
    embree = ers.EmbreeScene()
    t0 = time.perf_counter()
    emc.TriangleMesh(embree, vertices, indices)
    t1 = time.perf_counter()
    del vertices, indices
    r2 = rss_bytes()
    embree.run(np.zeros((1, 3), np.float32), np.array([[0.0, 0.0, 1.0]], np.float32))
    t2 = time.perf_counter()
    r3 = rss_bytes()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(f"triangles={nt} vertices={nv} tessellation={(r1 - r0) / nt:.1f} B/tri "
          f"embree_buffers={(r2 - r0) / nt:.1f} B/tri bvh={(r3 - r2) / nt:.1f} B/tri "
          f"peak={(peak - r0) / nt:.1f} B/tri mesh_copy_s={t1 - t0:.3f} bvh_build_s={t2 - t1:.3f}")


if __name__ == "__main__":
    main(sys.argv[1:])
