"""A brute-force oracle for the testing kit (``dispbench.testing``): the level-N micro-surface
of a scene built in numpy, and the first hit of each ray over all of its triangles.

It shares nothing with the C++ tracers but the scene's own height evaluator
(``Scene.heights``, which defines the surface): the grid points, the two triangles of each
cell, their winding, the intersection (Moller-Trumbore in float64), the base barycentrics and
the normals are computed here from the definitions in docs/algorithm.md. It handles one level
for every face and no texture seams (a point on a shared edge is evaluated from each face),
which is what the kit's scene needs; ``tests/brute.py`` is the test suite's fuller version.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..datasets import Rays, Scene


@functools.cache
def cell_corners(N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The N^2 cells of the level-N grid: (N^2, 3) the indices of their corners among the
    grid points, the (P, 3) grid points' barycentrics (a, b, c) = (i, j, k) / N, and the
    starts of tiles of about 16 x 16 cells (the cells are listed tile by tile; one tile up to
    N = 16).

    A lower cell at (i, j, k), i + j + k = N - 1, has corners (i+1, j, k), (i, j+1, k),
    (i, j, k+1); for k >= 1 the upper cell beside it has corners (i, j+1, k), (i+1, j, k),
    (i+1, j+1, k-1). Both list their corners in the base triangle's winding (the upper cell is
    the lower one turned by half a turn), so each micro-triangle's normal
    (S1 - S0) x (S2 - S0) points to the side of the base face's (p1 - p0) x (p2 - p0).
    """
    i, j = np.concatenate([np.full(N + 1 - q, q) for q in range(N + 1)]), \
        np.concatenate([np.arange(N + 1 - q) for q in range(N + 1)])
    pts = np.stack([i, j, N - i - j], axis=1) / N

    def index(i: np.ndarray, j: np.ndarray) -> np.ndarray:  # position of (i, j) in pts
        return i * (N + 1) - i * (i - 1) // 2 + j

    li, lj = i[i + j < N], j[i + j < N]                        # lower cells: i + j <= N - 1
    lower = np.stack([index(li + 1, lj), index(li, lj + 1), index(li, lj)], axis=1)
    ui, uj = i[i + j < N - 1], j[i + j < N - 1]                 # upper cells: k >= 1
    upper = np.stack([index(ui, uj + 1), index(ui + 1, uj), index(ui + 1, uj + 1)], axis=1)
    cells = np.concatenate([lower, upper])
    at = np.concatenate([np.stack([li, lj], 1), np.stack([ui, uj], 1)])
    assert len(cells) == N * N
    side = max(16, N // 16)
    key = (at[:, 0] // side) * (N // side + 1) + at[:, 1] // side
    order = np.argsort(key, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(key[order]) != 0])
    return cells[order], pts, starts


class MicroSurface:
    """The level-N micro-surface of a scene, one face at a time (``face_triangles``)."""

    def __init__(self, scene: Scene, N: int) -> None:
        self.scene, self.N = scene, int(N)
        self.cells, self.grid, self.tile_starts = cell_corners(self.N)

    @property
    def num_faces(self) -> int:
        return self.scene.num_faces

    def face_triangles(self, f: int) -> np.ndarray:
        """Face f's N^2 micro-triangles as (N^2, 3, 3) displaced corners, tile by tile:
        S = P + h(P, n) n with P = a p0 + b p1 + c p2, n = a n0 + b n1 + c n2 (not
        renormalised), h from the scene's evaluator."""
        tri = self.scene.faces[f]
        P = self.grid @ self.scene.vertices[tri]
        n = self.grid @ self.scene.normals[tri]
        h = self.scene.heights(np.full(len(self.grid), f), self.grid)
        return (P + h[:, None] * n)[self.cells]

    def tiles(self) -> list[slice]:
        """The tiles, as slices of the cells."""
        ends = [*self.tile_starts[1:], len(self.cells)]
        return [slice(int(a), int(b)) for a, b in zip(self.tile_starts, ends, strict=True)]

    def corner_bary(self, cells: np.ndarray) -> np.ndarray:
        """(k, 3 corners, 2) base barycentrics (b, c) of the corners of these cells."""
        return self.grid[self.cells[cells]][:, :, 1:]


def micro_surface(scene: Scene, N: int) -> MicroSurface:
    """The level-N micro-surface of ``scene`` (one level for every face)."""
    return MicroSurface(scene, N)


@dataclass
class OracleHits:
    """First hits as the kit compares them: t (+inf), prim (-1), bary (b, c), unit normal."""

    t: np.ndarray
    prim: np.ndarray
    bary: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.prim >= 0


def _moller_trumbore(tri: np.ndarray, o: np.ndarray, d: np.ndarray, t0: np.ndarray,
                     t1: np.ndarray, eps: float) -> tuple[np.ndarray, ...]:
    """(rays, tris) t (+inf where missed or outside [t0, t1]) and the (u, v) of each pair;
    ``eps`` widens every triangle in barycentric terms so that a ray through a shared edge
    hits at least one of its two triangles."""
    A, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    pv = np.cross(d[:, None, :], e2[None])
    det = np.einsum("rtk,tk->rt", pv, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        tv = o[:, None, :] - A[None]
        u = np.einsum("rtk,rtk->rt", tv, pv) * inv
        qv = np.cross(tv, e1[None])
        v = np.einsum("rk,rtk->rt", d, qv) * inv
        t = np.einsum("rtk,tk->rt", qv, e2) * inv
    ok = (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & np.isfinite(t)
    ok &= (t >= t0[:, None]) & (t <= t1[:, None])
    return np.where(ok, t, np.inf), u, v


def _box_rays(lo: np.ndarray, hi: np.ndarray, o: np.ndarray, inv_d: np.ndarray,
              d: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """(rays, boxes) whether each ray's [t0, t1] meets each box (slab test)."""
    with np.errstate(invalid="ignore"):
        ta = (lo[None] - o[:, None]) * inv_d[:, None]
        tb = (hi[None] - o[:, None]) * inv_d[:, None]
    near = np.nanmax(np.minimum(ta, tb), axis=2)
    far = np.nanmin(np.maximum(ta, tb), axis=2)
    inside = np.all((d[:, None] != 0) | ((o[:, None] >= lo[None]) & (o[:, None] <= hi[None])),
                    axis=2)
    return inside & (far >= np.maximum(near, t0[:, None])) & (near <= t1[:, None])


def first_hits(surface: MicroSurface, rays: Rays, eps: float = 1e-12) -> OracleHits:
    """The first hit in [t_min, t_max] of each ray over every micro-triangle, with its base
    face, base barycentrics and the micro-triangle's unit normal in the winding of
    ``cell_corners``. A tile's triangles are tried only for rays meeting the box of their
    corners, padded by 1e-9 of the face's extent (culling only: every triangle a ray can hit
    is tried)."""
    o, d, t0, t1 = rays.origins, rays.directions, rays.t_min, rays.t_max
    n = len(o)
    t_out = np.full(n, np.inf)
    prim = np.full(n, -1, np.int32)
    bary = np.zeros((n, 2))
    normal = np.zeros((n, 3))
    with np.errstate(divide="ignore"):
        inv_d = 1.0 / d
    tiles = surface.tiles()
    for f in range(surface.num_faces):
        tri = surface.face_triangles(f)
        cell_lo = np.minimum(np.minimum(tri[:, 0], tri[:, 1]), tri[:, 2])
        cell_hi = np.maximum(np.maximum(tri[:, 0], tri[:, 1]), tri[:, 2])
        face_lo, face_hi = cell_lo.min(axis=0, keepdims=True), cell_hi.max(axis=0, keepdims=True)
        pad = 1e-9 * float((face_hi - face_lo).max() or 1.0)
        face = _box_rays(face_lo - pad, face_hi + pad, o, inv_d, d, t0,
                         np.minimum(t1, t_out))[:, 0]
        cand = np.flatnonzero(face)
        if not len(cand):
            continue
        lo = np.minimum.reduceat(cell_lo, surface.tile_starts) - pad
        hi = np.maximum.reduceat(cell_hi, surface.tile_starts) + pad
        meets = _box_rays(lo, hi, o[cand], inv_d[cand], d[cand], t0[cand], t1[cand])
        for k in np.flatnonzero(meets.any(axis=0)):
            cells = np.arange(tiles[k].start, tiles[k].stop)
            r = cand[meets[:, k]]
            t, u, v = _moller_trumbore(tri[cells], o[r], d[r], t0[r], t1[r], eps)
            j = np.argmin(t, axis=1)
            tj = t[np.arange(len(r)), j]
            better = tj < t_out[r]
            if not better.any():
                continue
            r, j, tj = r[better], j[better], tj[better]
            uj, vj = u[better, j], v[better, j]
            t_out[r] = tj
            prim[r] = f
            cb = surface.corner_bary(cells[j])
            bary[r] = ((1 - uj - vj)[:, None] * cb[:, 0] + uj[:, None] * cb[:, 1]
                       + vj[:, None] * cb[:, 2])
            s = tri[cells[j]]
            c = np.cross(s[:, 1] - s[:, 0], s[:, 2] - s[:, 0])
            normal[r] = c / np.linalg.norm(c, axis=1, keepdims=True)
    return OracleHits(t_out, prim, bary, normal)
