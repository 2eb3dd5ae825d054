"""One-run benchmark of pretess (and direct, for comparison) on the icosphere.

    python -m dispbench.methods.pretess.bench_icosphere [N ...]

256 x 256 primary camera rays; per (method, N, threads): build seconds (for pretess also split
into tessellation / embreex mesh copy / BVH build), memory_bytes and Mrays/s (median and best
of 5 traces after one warm-up trace; on a shared machine the best is the less disturbed).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ...datasets import Camera
from ...datasets.scenes import SCENES
from ..registry import create


def main(argv: list[str]) -> None:
    """Print one Markdown table row per configuration."""
    levels = [int(a) for a in argv] or [1, 16, 64, 256]
    scene = SCENES["icosphere"]()
    rays = Camera(**scene.meta["camera"]).rays(256, 256)
    print("| method | N | threads | micro-triangles | build s (tess / mesh / bvh) | memory_bytes "
          "| Mrays/s median | Mrays/s best | hits |")
    print("|---|---|---|---|---|---|---|---|---|")
    for method in ("pretess", "direct"):
        for N in levels:
            for threads in (1, 2):
                m = create(method, N=N, threads=threads)
                st = m.prepare(scene)
                h = m.trace(rays)
                times = []
                for _ in range(5):
                    t0 = time.perf_counter()
                    h = m.trace(rays)
                    times.append(time.perf_counter() - t0)
                med = len(rays) / float(np.median(times)) / 1e6
                best = len(rays) / float(np.min(times)) / 1e6
                split = ""
                if "bvh_build_s" in st.extra:
                    x = st.extra
                    split = (f" ({x['tessellate_s']:.4f} / {x['embree_mesh_s']:.4f} / "
                             f"{x['bvh_build_s']:.4f})")
                print(f"| {method} | {N} | {threads} | {st.micro_triangles:,} | "
                      f"{st.build_s:.4f}{split} | {m.memory_bytes():,} | {med:.2f} | {best:.2f} | "
                      f"{int(h.hit.sum())} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
