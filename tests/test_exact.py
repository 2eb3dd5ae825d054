"""direct is exact: it equals the brute-force micro-surface on twisted walls, on rays through
edge grid points and the rulings' common point, and across level transitions of displacements
that read barycentrics."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import dispbench as db

from brute import brute_force, first_hits, micro_mesh_levels
from conftest import assert_clean_walk, shared_scene
from meshes import tilted_icosphere


def tilted_torus(seed: int = 3, max_tilt_deg: float = 25.0) -> db.Scene:
    """A coarse torus (16 x 8 quads) with analytic normals tilted by up to 25 degrees and a
    scaled off-centre sphere displacement: every side wall is twisted."""
    mesh = trimesh.creation.torus(major_radius=1.0, minor_radius=0.35, major_sections=16,
                                  minor_sections=8)
    v = np.asarray(mesh.vertices)
    ring = v.copy()
    ring[:, 2] = 0
    ring = ring / np.linalg.norm(ring, axis=1, keepdims=True)
    n = v - ring
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    perp = np.cross(n, rng.normal(size=n.shape))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    ang = np.radians(rng.uniform(0, max_tilt_deg, len(v)))[:, None]
    n = np.cos(ang) * n + np.sin(ang) * perp
    spec = {"type": "scale", "factor": 0.1,
            "of": {"type": "sphere", "radius": 1.5, "center": [0.2, 0.1, 0.0]}}
    return db.Scene(v, mesh.faces, n, displacement=spec, name="tilted-torus")


SCENES = {"tilted-icosphere": tilted_icosphere, "tilted-torus": tilted_torus}


def _rays(scene: db.Scene, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Rays from outside at surface points, a third of them grazing, plus rays from inside."""
    rng = np.random.default_rng(seed)
    c, r = scene.vertices.mean(0), scene.size
    k = n // 3
    on = scene.vertices[rng.integers(0, len(scene.vertices), n)] + rng.normal(size=(n, 3)) * 0.05
    o = c + rng.normal(size=(n, 3)) * r
    d = on - o
    # Grazing: along a random tangent of a vertex, from a little above it.
    vi = rng.integers(0, len(scene.vertices), k)
    nv = scene.normals[vi] / np.linalg.norm(scene.normals[vi], axis=1, keepdims=True)
    tan = np.cross(nv, rng.normal(size=(k, 3)))
    o[:k] = scene.vertices[vi] + 0.03 * nv - tan
    d[:k] = tan + rng.normal(size=(k, 3)) * 0.02
    # Rays through base vertices and base-edge midpoints (grid points at every even N).
    k2 = n // 6
    f = rng.integers(0, len(scene.faces), k2)
    w = rng.integers(0, 2, (k2, 1)).astype(float)
    a, b = scene.faces[f, 0], scene.faces[f, 1]
    P = (1 - 0.5 * w) * scene.vertices[a] + 0.5 * w * scene.vertices[b]
    o[k:k + k2] = c + rng.normal(size=(k2, 3)) * r
    d[k:k + k2] = P - o[k:k + k2]
    return o, d


def _check(scene: db.Scene, N: int, o: np.ndarray, d: np.ndarray, min_hits: float = 0.3) -> None:
    t_ref, f_ref = first_hits(scene, N, o, d)
    m = db.method("direct", N=N, threads=2)
    m.prepare(scene)
    h = m.trace(o, d)
    assert_clean_walk(h)
    ref = np.isfinite(t_ref)
    assert ref.sum() > min_hits * len(o)
    wrong_miss = ref & ~h.hit
    false_hit = h.hit & ~ref
    both = ref & h.hit
    farther = both & (h.t > t_ref * (1 + 1e-9) + 1e-12)
    assert wrong_miss.sum() == 0 and false_hit.sum() == 0 and farther.sum() == 0, (
        f"N={N}: {wrong_miss.sum()} missed, {false_hit.sum()} false, {farther.sum()} farther "
        f"of {len(o)}; first missed ray {np.flatnonzero(wrong_miss)[:1]}")
    np.testing.assert_allclose(h.t[both], t_ref[both], rtol=1e-9)
    # A different base face only where the hit lies on their shared edge (equal t).
    np.testing.assert_array_equal(h.prim[both], f_ref[both])


@pytest.mark.parametrize("name", list(SCENES))
@pytest.mark.parametrize("N", [1, 2, 3, 5, 8, 17])
def test_direct_is_exact_on_twisted_meshes(name, N, rng_seed):
    scene = SCENES[name]()
    o, d = _rays(scene, 3000 if N < 17 else 1500, rng_seed + N)
    _check(scene, N, o, d)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENES))
@pytest.mark.parametrize("N", [1, 2, 3, 5, 8, 17])
def test_direct_is_exact_on_twisted_meshes_1e5(name, N, rng_seed):
    """The issue's bar: 10^5 rays per N, zero wrong answers."""
    scene = SCENES[name]()
    o, d = _rays(scene, 100_000, rng_seed + 100 + N)
    _check(scene, N, o, d)


def test_single_twisted_face_reproducer():
    """A torus face whose hit lies inside the walked face, hidden by its twisted side walls."""
    V = [[-1, 0, .35], [-.695231014, -.287974115, .247487373], [-.752512627, 0, .247487373]]
    Nr = [[0, 0, 1], [.653281482, .27059805, .707106781], [.707106781, 0, .707106781]]
    sc = db.Scene(V, [[0, 1, 2]], Nr, displacement={
        "type": "scale", "factor": 0.1,
        "of": {"type": "sphere", "radius": 1.5, "center": [0.2, 0.1, 0]}})
    o = np.array([[-1.5842247491967063, -0.39366217770814804, -0.7071676964414924]])
    d = np.array([[0.4200191300173829, 0.1579614720914291, 0.5524478116393496]])
    for N in (2, 3, 4, 5, 7):
        t_ref, _ = first_hits(sc, N, o, d)
        m = db.method("direct", N=N)
        m.prepare(sc)
        h = m.trace(o, d)
        assert np.isfinite(t_ref[0])
        np.testing.assert_allclose(h.t, t_ref, rtol=1e-9)
    rng = np.random.default_rng(5)
    tgt = np.asarray(V).mean(0) + rng.normal(size=(4000, 3)) * 0.15
    org = tgt - rng.normal(size=(4000, 3))
    for N in (2, 3, 4, 5):
        _check(sc, N, org, tgt - org, min_hits=0.1)


def _edge_grid_points(scene: db.Scene, N: int) -> np.ndarray:
    V = scene.vertices
    pts = []
    for f in scene.faces:
        for e in range(3):
            a, b = sorted((f[(e + 1) % 3], f[(e + 2) % 3]))
            for k in range(N + 1):
                pts.append(((N - k) / N) * V[a] + (k / N) * V[b])
    return np.unique(np.asarray(pts), axis=0)


@pytest.mark.parametrize("N", [1, 4, 7, 64, 1000])
def test_centre_rays_through_edge_grid_points_hit_the_sphere(N):
    """Every ruling meets a ray from the centre: the side test is degenerate, the face is
    searched exactly, and the displaced grid point on the unit sphere is hit."""
    scene = db.scene("icosphere")
    pts = _edge_grid_points(scene, min(N, 40))
    if N > 40:  # all grid points of every edge at N would be 30,030; take a seeded sample
        rng = np.random.default_rng(N)
        f = rng.integers(0, len(scene.faces), 3000)
        e = rng.integers(0, 3, 3000)
        k = rng.integers(0, N + 1, 3000)
        a = scene.faces[f, (e + 1) % 3]
        b = scene.faces[f, (e + 2) % 3]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        pts = ((N - k) / N)[:, None] * scene.vertices[lo] + (k / N)[:, None] * scene.vertices[hi]
    m = db.method("direct", N=N, threads=2)
    m.prepare(scene)
    h = m.trace(np.zeros_like(pts), pts)
    assert_clean_walk(h)
    assert h.hit.all(), f"{(~h.hit).sum()} of {len(pts)} centre rays leak at N={N}"
    r = np.linalg.norm(h.points(db.Rays.make(np.zeros_like(pts), pts)), axis=1)
    np.testing.assert_allclose(r, 1.0, atol=1e-9)


def test_smooth_level_transitions_have_no_cracks(rng_seed):
    """Per-face levels 2 and 37 on icosphere-smooth: the snapped edge point is evaluated at its
    own (coarse) barycentrics, so 10^5 rays from inside never leak."""
    scene = shared_scene("icosphere-smooth")
    F = len(scene.faces)
    levels = np.where(np.arange(F) % 2 == 0, 2, 37).astype(np.int32)
    rng = np.random.default_rng(rng_seed)
    n = 100_000
    o = rng.normal(size=(n, 3))
    o *= (0.5 * rng.uniform(0, 1, n) ** (1 / 3) / np.linalg.norm(o, axis=1))[:, None]
    d = rng.normal(size=(n, 3))
    m = db.method("direct", N=levels, threads=2)
    m.prepare(scene)
    h = m.trace(o, d)
    assert_clean_walk(h)
    assert h.hit.all(), f"{(~h.hit).sum()} of {n} rays leak"


@pytest.mark.parametrize("name", ["icosphere", "tilted-icosphere"])
@pytest.mark.parametrize("lo,hi", [(1, 4), (2, 9)])
def test_direct_is_exact_with_per_face_levels(name, lo, hi, rng_seed):
    """Random per-face levels: snapped edge points are tested along the strip (walk) or taken
    into the node bounds (exact search); same first hit as brute force over the snapped
    micro-surface."""
    scene = db.scene("icosphere") if name == "icosphere" else tilted_icosphere()
    rng = np.random.default_rng(rng_seed + lo)
    levels = rng.integers(lo, hi + 1, scene.num_faces).astype(np.int32)
    tris, face_of = micro_mesh_levels(scene, levels)
    o, d = _rays(scene, 1500, rng_seed + hi)
    # Plus rays from inside: a leak would show as a miss.
    o2 = rng.normal(size=(500, 3)) * 0.2
    o, d = np.concatenate([o, o2]), np.concatenate([d, rng.normal(size=(500, 3))])
    m = db.method("direct", N=levels, threads=2)
    m.prepare(scene)
    h = m.trace(o, d)
    assert_clean_walk(h)
    # Snapping folds the surface along fine edges next to coarse ones, so rays through edge
    # points can be tangent to it: a hit is required where the triangles shrunk by 1e-9 are
    # hit at the nearest fat hit, a miss where even the widened ones are missed; in between
    # (tangent rays) either answer is right, at no nearer t than the widened triangles give.
    t_fat, i_fat = brute_force(tris, o, d, eps=1e-9)
    t_thin, _ = brute_force(tris, o, d, eps=-1e-9)
    sure = np.isfinite(t_thin) & (t_thin <= t_fat * (1 + 1e-9))
    none = ~np.isfinite(t_fat)
    assert h.hit[sure].all() and not h.hit[none].any()
    np.testing.assert_allclose(h.t[sure], t_fat[sure], rtol=1e-9)
    np.testing.assert_array_equal(h.prim[sure], face_of[i_fat[sure]])
    rest = ~sure & ~none & h.hit
    assert np.all(h.t[rest] >= t_fat[rest] * (1 - 1e-9))
    assert np.all(h.t[rest] <= t_thin[rest] * (1 + 1e-9))
    assert sure.sum() > 0.5 * len(o)
