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


def texture_h(spec: dict, uv: np.ndarray) -> np.ndarray:
    """The texture spec at uv (M,2): offset + amplitude * bilinear image, texel centres at
    ((c + 0.5) / W, (r + 0.5) / H), repeat or clamp addressing."""
    img = np.asarray(spec["image"], np.float64)
    H, W = img.shape
    su, sv = spec["scale"] if isinstance(spec["scale"], list) else (spec["scale"],) * 2
    x, y = su * uv[:, 0] * W - 0.5, sv * uv[:, 1] * H - 0.5
    c0, r0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    tx, ty = x - c0, y - r0

    def at(r, c):
        if spec["wrap"] == "repeat":
            return img[r % H, c % W]
        return img[np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)]

    top = (1 - tx) * at(r0, c0) + tx * at(r0, c0 + 1)
    bot = (1 - tx) * at(r0 + 1, c0) + tx * at(r0 + 1, c0 + 1)
    return spec["offset"] + spec["amplitude"] * ((1 - ty) * top + ty * bot)


class _SeamUV:
    """uv of grid points under the seam rule: a point on a base edge takes the uv of the
    lowest-index face holding that edge, a base vertex that of the lowest-index face holding
    the vertex, an interior point its own face's."""

    def __init__(self, scene) -> None:
        self.F = np.asarray(scene.faces)
        self.corner_uv = np.asarray(scene.uv, np.float64)
        if self.corner_uv.ndim == 2:
            self.corner_uv = self.corner_uv[self.F]
        self.edge_face: dict[tuple[int, int], int] = {}
        self.vertex_face: dict[int, int] = {}
        for f, tri in enumerate(self.F.tolist()):
            for c in range(3):
                self.vertex_face.setdefault(tri[c], f)
                e = tuple(sorted((tri[(c + 1) % 3], tri[(c + 2) % 3])))
                self.edge_face.setdefault(e, f)

    def corner(self, g: int, v: int) -> np.ndarray:
        return self.corner_uv[g, list(self.F[g]).index(v)]

    def at(self, f: int, bary: np.ndarray) -> np.ndarray:
        tri = self.F[f].tolist()
        out = bary @ self.corner_uv[f]
        for m, b in enumerate(bary):
            nz = np.flatnonzero(b > 0)
            if len(nz) == 1:
                v = tri[nz[0]]
                out[m] = self.corner(self.vertex_face[v], v)
            elif len(nz) == 2:
                va, vb = tri[nz[0]], tri[nz[1]]
                g = self.edge_face[tuple(sorted((va, vb)))]
                out[m] = b[nz[0]] * self.corner(g, va) + b[nz[1]] * self.corner(g, vb)
        return out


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
    seam = _SeamUV(scene) if scene.displacement["type"] == "texture" else None
    for f in range(len(F)):
        p = V[F[f]]
        n = Nrm[F[f]]
        P = np.einsum("cq,qd->cd", g.reshape(-1, 3), p)
        nn = np.einsum("cq,qd->cd", g.reshape(-1, 3), n)
        if seam is not None:
            h = texture_h(scene.displacement, seam.at(f, g.reshape(-1, 3)))
        else:
            h = height(scene.displacement, P, nn)
        S = (P + h[:, None] * nn).reshape(-1, 3, 3)
        tris.append(S)
        face_of.append(np.full(len(S), f))
        bary.append(g)
    return np.concatenate(tris), np.concatenate(face_of), np.concatenate(bary)


def brute_force(tris: np.ndarray, o: np.ndarray, d: np.ndarray, tmin=None, tmax=None,
                chunk: int = 64, eps: float = 1e-12):
    """First hit of each ray over all triangles (Moller-Trumbore, float64). ``eps`` widens
    (> 0) or narrows (< 0) each triangle by that much in barycentric terms.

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
        ok = (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & np.isfinite(t)
        ok &= (t >= tmin[s:s + chunk, None]) & (t <= tmax[s:s + chunk, None])
        t = np.where(ok, t, np.inf)
        j = np.argmin(t, axis=1)
        tj = t[np.arange(len(j)), j]
        t_out[s:s + chunk] = tj
        idx_out[s:s + chunk] = np.where(np.isfinite(tj), j, -1)
    return t_out, idx_out


def first_hits(scene, N: int, o: np.ndarray, d: np.ndarray):
    """Brute force over the level-N micro-surface, culled per base face by the box of its six
    prism corners (every micro-triangle of the face lies in their hull).

    Same answer as ``brute_force`` over ``micro_mesh`` but about F times less work, so 10^5
    rays at N = 17 stay affordable. Returns t (+inf on a miss) and the base face (-1)."""
    tris, face_of, _ = micro_mesh(scene, N)
    o = np.asarray(o, np.float64)
    d = np.asarray(d, np.float64)
    n = len(o)
    t_out = np.full(n, np.inf)
    f_out = np.full(n, -1)
    per = N * N
    lo, hi = scene.h_lo, scene.h_hi
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
    for f in range(len(scene.faces)):
        p = scene.vertices[scene.faces[f]]
        nr = scene.normals[scene.faces[f]]
        corners = np.concatenate([p + lo[f] * nr, p + hi[f] * nr])
        tri = tris[f * per:(f + 1) * per]
        bmin = np.minimum(corners.min(0), tri.reshape(-1, 3).min(0)) - 1e-9
        bmax = np.maximum(corners.max(0), tri.reshape(-1, 3).max(0)) + 1e-9
        with np.errstate(invalid="ignore"):
            ta, tb = (bmin - o) * inv, (bmax - o) * inv
        tnear = np.nanmax(np.minimum(ta, tb), axis=1)
        tfar = np.nanmin(np.maximum(ta, tb), axis=1)
        inside_slab = np.all((d != 0) | ((o >= bmin) & (o <= bmax)), axis=1)
        sel = np.flatnonzero(inside_slab & (tfar >= np.maximum(tnear, 0)) & (tnear < t_out))
        if len(sel) == 0:
            continue
        t, _ = brute_force(tri, o[sel], d[sel])
        better = t < t_out[sel]
        t_out[sel[better]] = t[better]
        f_out[sel[better]] = face_of[f * per]
    return t_out, f_out


def micro_mesh_levels(scene, levels):
    """micro_mesh with one level per face: on an edge towards a coarser neighbour (level Ne),
    each displaced edge point is snapped to the neighbour's nearest level-Ne point, counted
    from the edge's lower-index vertex (the conforming rule of docs/methods.md). Returns (T,3,3)
    corners and (T,) face ids; the sphere/constant/sum/scale specs only."""
    V, F, Nrm = scene.vertices, scene.faces, scene.normals
    levels = np.asarray(levels, np.int64)
    edge_level: dict[tuple[int, int], int] = {}
    for f, tri in enumerate(F):
        for e in range(3):
            key = tuple(sorted((int(tri[(e + 1) % 3]), int(tri[(e + 2) % 3]))))
            edge_level[key] = min(edge_level.get(key, levels[f]), levels[f])
    tris, face_of = [], []
    for f, tri in enumerate(F):
        N = int(levels[f])

        def point(g, f=f, tri=tri, N=N):
            g = list(g)
            zeros = [q for q in range(3) if g[q] == 0]
            if len(zeros) == 1:
                e = zeros[0]
                a, b = (e + 1) % 3, (e + 2) % 3
                va, vb = int(tri[a]), int(tri[b])
                Ne = edge_level[tuple(sorted((va, vb)))]
                if Ne < N:
                    lo_c, hi_v = (a, vb) if va < vb else (b, va)
                    lo_v = min(va, vb)
                    from_lo = g[b] if va < vb else g[a]
                    coarse = (2 * from_lo * Ne + N) // (2 * N)
                    w_lo, w_hi = (Ne - coarse) / Ne, coarse / Ne
                    P = w_lo * V[lo_v] + w_hi * V[hi_v]
                    n = w_lo * Nrm[lo_v] + w_hi * Nrm[hi_v]
                    return P + height(scene.displacement, P[None], n[None])[0] * n
            w = np.asarray(g, np.float64) / N
            P = w @ V[tri]
            n = w @ Nrm[tri]
            return P + height(scene.displacement, P[None], n[None])[0] * n

        for i in range(N):
            for j in range(N - i):
                k = N - 1 - i - j
                cells = [[(i + 1, j, k), (i, j + 1, k), (i, j, k + 1)]]
                if k >= 1:
                    cells.append([(i, j + 1, k), (i + 1, j, k), (i + 1, j + 1, k - 1)])
                for c in cells:
                    tris.append([point(g) for g in c])
                    face_of.append(f)
    return np.asarray(tris), np.asarray(face_of)
