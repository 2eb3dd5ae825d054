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

from dataclasses import dataclass

import numpy as np

from ..datasets import Rays, Scene


def cell_corners(N: int) -> np.ndarray:
    """The N^2 cells of the level-N grid as (N^2, 3 corners, 3) barycentrics (a, b, c).

    A lower cell at (i, j, k), i + j + k = N - 1, has corners (i+1, j, k), (i, j+1, k),
    (i, j, k+1); an upper cell at i + j + k = N - 2 has corners (i, j+1, k+1), (i+1, j, k+1),
    (i+1, j+1, k). Both list their corners in the base triangle's winding (the upper cell is
    the lower one turned by half a turn), so each micro-triangle's normal
    (S1 - S0) x (S2 - S0) points to the side of the base face's (p1 - p0) x (p2 - p0).
    """
    cells = []
    for i in range(N):
        for j in range(N - i):
            k = N - 1 - i - j
            cells.append([(i + 1, j, k), (i, j + 1, k), (i, j, k + 1)])
            if k >= 1:
                cells.append([(i, j + 1, k), (i + 1, j, k), (i + 1, j + 1, k - 1)])
    g = np.asarray(cells, np.float64) / N
    assert len(g) == N * N
    return g


@dataclass
class MicroSurface:
    """The level-N micro-triangles of a scene, face by face (N^2 per face, in order)."""

    N: int
    triangles: np.ndarray   # (F N^2, 3, 3) displaced corners
    face: np.ndarray        # (F N^2,) base face of each
    corner_bary: np.ndarray  # (N^2, 3, 2) base barycentrics (b, c) of the corners, per cell


def micro_surface(scene: Scene, N: int) -> MicroSurface:
    """Every level-N micro-triangle: corner S = P + h(P, n) n with P = a p0 + b p1 + c p2 and
    n = a n0 + b n1 + c n2 (not renormalised), h from the scene's evaluator."""
    g = cell_corners(N)
    F = scene.faces
    nf = len(F)
    w = np.tile(g.reshape(-1, 3), (nf, 1))                      # (F N^2 3, 3)
    fid = np.repeat(np.arange(nf), 3 * N * N)
    p, n = scene.vertices[F][fid], scene.normals[F][fid]        # (M, 3 corners, 3)
    P = np.einsum("mq,mqd->md", w, p)
    nn = np.einsum("mq,mqd->md", w, n)
    h = scene.heights(fid, w)
    S = (P + h[:, None] * nn).reshape(-1, 3, 3)
    return MicroSurface(N, S, np.repeat(np.arange(nf), N * N), g[:, :, 1:])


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


def first_hits(surface: MicroSurface, rays: Rays, eps: float = 1e-12,
               chunk: int = 2_000_000) -> OracleHits:
    """The first hit in [t_min, t_max] of each ray over every micro-triangle (a face's are
    tried only for rays meeting the box of its displaced corners, padded by 1e-9 of the
    scene's extent), with its base face, base barycentrics and the micro-triangle's unit
    normal in the winding of ``cell_corners``."""
    o, d, t0, t1 = rays.origins, rays.directions, rays.t_min, rays.t_max
    n, per = len(o), surface.N * surface.N
    t_out = np.full(n, np.inf)
    prim = np.full(n, -1, np.int32)
    bary = np.zeros((n, 2))
    normal = np.zeros((n, 3))
    pts = surface.triangles.reshape(-1, 3)
    pad = 1e-9 * float(np.ptp(pts, axis=0).max() or 1.0)
    with np.errstate(divide="ignore"):
        inv_d = 1.0 / d
    for f in range(len(surface.triangles) // per):
        tri = surface.triangles[f * per:(f + 1) * per]
        lo = tri.reshape(-1, 3).min(axis=0) - pad
        hi = tri.reshape(-1, 3).max(axis=0) + pad
        with np.errstate(invalid="ignore"):
            ta, tb = (lo - o) * inv_d, (hi - o) * inv_d
        near = np.nanmax(np.minimum(ta, tb), axis=1)
        far = np.nanmin(np.maximum(ta, tb), axis=1)
        inside = np.all((d != 0) | ((o >= lo) & (o <= hi)), axis=1)
        sel = np.flatnonzero(inside & (far >= np.maximum(near, t0)) & (near <= np.minimum(
            t1, t_out)))
        step = max(1, chunk // per)
        for s in range(0, len(sel), step):
            r = sel[s:s + step]
            t, u, v = _moller_trumbore(tri, o[r], d[r], t0[r], t1[r], eps)
            j = np.argmin(t, axis=1)
            tj = t[np.arange(len(r)), j]
            better = tj < t_out[r]
            if not better.any():
                continue
            r, j, tj = r[better], j[better], tj[better]
            uj, vj = u[better, j], v[better, j]
            t_out[r] = tj
            prim[r] = f
            cb = surface.corner_bary[j]                          # (k, 3, 2)
            bary[r] = ((1 - uj - vj)[:, None] * cb[:, 0] + uj[:, None] * cb[:, 1]
                       + vj[:, None] * cb[:, 2])
            c = np.cross(tri[j, 1] - tri[j, 0], tri[j, 2] - tri[j, 0])
            normal[r] = c / np.linalg.norm(c, axis=1, keepdims=True)
    return OracleHits(t_out, prim, bary, normal)
