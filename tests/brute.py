"""Plain numpy references for the tests: the level-N micro-surface built independently of the
C++ grid code, and brute-force ray/triangle intersection over all of its triangles."""

from __future__ import annotations

import numpy as np


def sphere_h(P: np.ndarray, n: np.ndarray, radius: float, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The sphere displacement: h with |P + h n - c| = R on the side n points to."""
    d = P - np.asarray(center)
    nn = np.einsum("ij,ij->i", n, n)
    nd = np.einsum("ij,ij->i", n, d)
    dd = np.einsum("ij,ij->i", d, d)
    disc = np.maximum(nd * nd - nn * (dd - radius * radius), 0.0)
    return (-nd + np.sqrt(disc)) / nn


def height(spec: dict, P: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Numpy evaluation of the constant, sphere, sum and scale specs."""
    t = spec["type"]
    if t == "constant":
        return np.full(len(P), float(spec["value"]))
    if t == "sphere":
        return sphere_h(P, n, spec["radius"], spec.get("center", (0, 0, 0)))
    if t == "sum":
        return sum(height(s, P, n) for s in spec["terms"])
    if t == "scale":
        return spec["factor"] * height(spec["of"], P, n)
    raise KeyError(t)


def micro_mesh(scene, N: int):
    """All level-N micro-triangles: (T,3,3) corners, (T,) face id, (T,3,3) corner barycentrics."""
    V, F, Nrm = scene.vertices, scene.faces, scene.normals
    tris, face_of, bary = [], [], []
    cells = []
    for i in range(N):
        for j in range(N - i):
            k = N - 1 - i - j
            cells.append([(i + 1, j, k), (i, j + 1, k), (i, j, k + 1)])  # lower
            if i + j + k == N - 1 and k >= 1:
                kk = k - 1  # upper cell (i, j, kk) with i + j + kk = N - 2
                cells.append([(i, j + 1, kk + 1), (i + 1, j, kk + 1), (i + 1, j + 1, kk)])
    g = np.asarray(cells, np.float64) / N  # (N^2, 3 corners, 3 bary)
    assert len(g) == N * N
    for f in range(len(F)):
        p = V[F[f]]
        n = Nrm[F[f]]
        P = np.einsum("cq,qd->cd", g.reshape(-1, 3), p)
        nn = np.einsum("cq,qd->cd", g.reshape(-1, 3), n)
        h = height(scene.displacement, P, nn)
        S = (P + h[:, None] * nn).reshape(-1, 3, 3)
        tris.append(S)
        face_of.append(np.full(len(S), f))
        bary.append(g)
    return np.concatenate(tris), np.concatenate(face_of), np.concatenate(bary)


def brute_force(tris: np.ndarray, o: np.ndarray, d: np.ndarray, tmin=None, tmax=None,
                chunk: int = 64):
    """First hit of each ray over all triangles (Moller-Trumbore, float64).

    Returns t (+inf on a miss) and the index of the triangle hit (-1 on a miss).
    """
    n = len(o)
    tmin = np.zeros(n) if tmin is None else np.broadcast_to(tmin, (n,))
    tmax = np.full(n, np.inf) if tmax is None else np.broadcast_to(tmax, (n,))
    A, B, C = tris[:, 0], tris[:, 1], tris[:, 2]
    e1, e2 = B - A, C - A
    t_out = np.full(n, np.inf)
    idx_out = np.full(n, -1)
    for s in range(0, n, chunk):
        oo, dd = o[s:s + chunk, None, :], d[s:s + chunk, None, :]
        pv = np.cross(dd, e2[None])
        det = np.einsum("rtk,tk->rt", pv, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = oo - A[None]
            u = np.einsum("rtk,rtk->rt", tv, pv) * inv
            qv = np.cross(tv, e1[None])
            v = np.einsum("rtk,rtk->rt", np.broadcast_to(dd, qv.shape), qv) * inv
            t = np.einsum("rtk,tk->rt", qv, e2) * inv
        eps = 1e-12
        ok = (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & np.isfinite(t)
        ok &= (t >= tmin[s:s + chunk, None]) & (t <= tmax[s:s + chunk, None])
        t = np.where(ok, t, np.inf)
        j = np.argmin(t, axis=1)
        tj = t[np.arange(len(j)), j]
        t_out[s:s + chunk] = tj
        idx_out[s:s + chunk] = np.where(np.isfinite(tj), j, -1)
    return t_out, idx_out
