"""Standalone reproduction: Embree (through embreex, robust scene flag on) misses a ray that
passes exactly through the shared vertex of a closed, welded fan of six triangles.

Nothing here uses dispbench: the seven float32 vertices are written out exactly (hex), the
six triangles share them by index (welded), and the ray's origin (0, 0, 0) and direction (the
centre vertex itself) are exactly representable, so the ray meets the fan at the centre
vertex, which all six triangles contain. A watertight test (Woop, Benthin and Wald 2013, here
in float64, where the float32 inputs are exact) reports a hit; Embree reports a miss.

The fan is the one-ring of an interior vertex of the level-23 icosphere tessellation that the
``pretess`` method traces; on that whole mesh 24 of its 5,292 vertices are missed this way by
rays from the centre (robust flag on; 1,264 with it off). Run it:

    python -m dispbench.harness.tools.embree_leak_repro

It prints both answers and exits 1 while Embree misses (0 once a version fixes it). The leak
benchmark (``dispbench leaks``) measures this property of the baseline on every scene.
"""

from __future__ import annotations

import sys

import numpy as np

# Float32 vertices (exact in hex), the centre vertex is index 3; six triangles around it.
VERTICES = [
    ["-0x1.0d4e1ep-1", "0x1.2ab1fep-1", "0x1.3cdcp-1"],
    ["-0x1.2590fap-1", "0x1.1c7822p-1", "0x1.34492p-1"],
    ["-0x1.03cba2p-1", "0x1.41f142p-1", "0x1.2daafp-1"],
    ["-0x1.1c7822p-1", "0x1.34492p-1", "0x1.2590fap-1"],
    ["-0x1.34492p-1", "0x1.2590fap-1", "0x1.1c7822p-1"],
    ["-0x1.127762p-1", "0x1.4b027p-1", "0x1.15eep-1"],
    ["-0x1.2ab1fep-1", "0x1.3cdcp-1", "0x1.0d4e1ep-1"],
]
TRIANGLES = [[0, 2, 3], [3, 1, 0], [1, 3, 4], [5, 3, 2], [3, 5, 6], [6, 4, 3]]
CENTRE = 3


def fan() -> tuple[np.ndarray, np.ndarray]:
    """The fan's float32 vertices (7, 3) and int32 triangles (6, 3)."""
    v = np.array([[float.fromhex(x) for x in row] for row in VERTICES], np.float32)
    return v, np.array(TRIANGLES, np.int32)


def watertight_hits(v: np.ndarray, tri: np.ndarray, o: np.ndarray, d: np.ndarray) -> list[int]:
    """Triangles the watertight test (Woop et al. 2013, float64) says the ray hits."""
    kz = int(np.argmax(np.abs(d)))
    kx, ky = (kz + 1) % 3, (kz + 2) % 3
    if d[kz] < 0:
        kx, ky = ky, kx
    sx, sy = d[kx] / d[kz], d[ky] / d[kz]
    out = []
    for i, (a, b, c) in enumerate(v.astype(np.float64)[tri] - o):
        ax, ay = a[kx] - sx * a[kz], a[ky] - sy * a[kz]
        bx, by = b[kx] - sx * b[kz], b[ky] - sy * b[kz]
        cx, cy = c[kx] - sx * c[kz], c[ky] - sy * c[kz]
        e = (cx * by - cy * bx, ax * cy - ay * cx, bx * ay - by * ax)
        if (min(e) < 0 and max(e) > 0) or sum(e) == 0:
            continue
        out.append(i)
    return out


def embree_hit(v: np.ndarray, tri: np.ndarray, o: np.ndarray, d: np.ndarray) -> int:
    """Embree's primID for the ray (-1: a miss), robust scene flag on."""
    import embreex.mesh_construction as emc
    import embreex.rtcore_scene as ers

    scene = ers.EmbreeScene(robust=True)
    emc.TriangleMesh(scene, v, tri)
    r = scene.run(o[None].astype(np.float32), d[None].astype(np.float32), output=True)
    return int(r["primID"][0])


def main() -> int:
    """Print both answers; exit status 1 while Embree misses the ray."""
    v, tri = fan()
    o, d = np.zeros(3), v[CENTRE].astype(np.float64)
    exact = watertight_hits(v, tri, o, d)
    embree = embree_hit(v, tri, o, d)
    import embreex

    print(f"embreex {getattr(embreex, '__version__', '?')}: ray (0,0,0) -> {d.tolist()}")
    print(f"watertight test (float64): hits triangles {exact}")
    print(f"Embree (robust flag on): primID {embree} ({'miss' if embree < 0 else 'hit'})")
    return 1 if embree < 0 else 0


if __name__ == "__main__":
    sys.exit(main())
