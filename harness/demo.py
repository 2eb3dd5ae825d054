"""A short demonstration: the icosphere traced by ``direct`` at a few N (primary rays)."""

from __future__ import annotations

import time

from ..datasets import Camera, make_scene
from ..methods.registry import create


def run_demo(levels: tuple[int, ...] = (1, 16, 64, 256), size: int = 256,
             threads: tuple[int, ...] = (1, 2), repeats: int = 3) -> list[dict[str, object]]:
    """Trace size x size primary rays at each N and thread count; print and return rows."""
    scene = make_scene("icosphere")
    rays = Camera(**scene.meta["camera"]).rays(size, size)
    rows = []
    print(f"{'N':>5} {'threads':>7} {'Mrays/s':>9} {'cells/ray':>10} {'hit %':>6} "
          f"{'memory':>10} {'overruns':>8}")
    for N in levels:
        for th in threads:
            m = create("direct", N=N, threads=th)
            m.prepare(scene)
            m.trace(rays)  # warm-up
            best = float("inf")
            for _ in range(repeats):
                t0 = time.perf_counter()
                hits = m.trace(rays)
                best = min(best, time.perf_counter() - t0)
            row = {
                "N": N, "threads": th, "mrays_per_s": len(rays) / best / 1e6,
                "cells_per_ray": float(hits.counters["cells"].mean()),
                "hit_fraction": float(hits.hit.mean()), "memory_bytes": m.memory_bytes(),
                "overruns": hits.stats["overruns"],
            }
            rows.append(row)
            print(f"{N:>5} {th:>7} {row['mrays_per_s']:>9.3f} {row['cells_per_ray']:>10.2f} "
                  f"{100 * row['hit_fraction']:>6.1f} {row['memory_bytes']:>10} "
                  f"{row['overruns']:>8}")
    return rows
