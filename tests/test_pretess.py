"""pretess: the welded tessellation, agreement with direct and with brute force, t ranges,
threads, and the memory guard."""

from __future__ import annotations

import resource
import time

import numpy as np
import pytest
import trimesh

import dispbench as db
from dispbench.datasets import Camera
from dispbench.methods.pretess import PretessMemoryError, _pretess
from dispbench.methods.pretess import method as pretess_method

from brute import brute_force, micro_mesh  # tests/ is on sys.path (no package)

# Tolerances on common hits (same base triangle). Embree intersects the float32-rounded
# micro-surface from a float32 origin: coordinates of size ~1-3.5 carry a relative rounding of
# 6e-8, i.e. a few 1e-7 of the scene size ACROSS the surface, which becomes |dt| cos(incidence)
# along the ray. So:
# - on every common hit, |dt| * |cos| <= NORMAL_TOL * scene.size (measured max 4.9e-7);
# - on hits with |cos| >= 0.05, |dt| / t <= T_REL_TOL (measured max 2.6e-6; a neighbouring
#   micro-triangle's t differs by 1e-3 and more at N <= 16, so this still pins the cell) and
#   the base barycentrics within BARY_TOL (measured max 3.2e-5: Embree's u, v are float32).
# Grazing hits (|cos| < 0.05) reached |dt| / t = 2.9e-5 and a barycentric error of 1.7e-4.
NORMAL_TOL = 2e-6
T_REL_TOL = 2e-5
BARY_TOL = 1e-4
GRAZING_COS = 0.05
# Fraction of rays that must agree on hit/miss and base triangle: float32 rounding
# may flip rays that pass within ~1e-7 of a base edge or of the silhouette.
AGREE = 0.999


def tilted_box() -> db.Scene:
    """A subdivided cube pushed partly towards a sphere, with vertex normals tilted up to ~25
    degrees (seeded), displaced by sphere + constant."""
    mesh = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    v, f = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
    v, f = trimesh.remesh.subdivide(v, f)
    v = np.asarray(v, np.float64)
    r = np.linalg.norm(v, axis=1, keepdims=True)
    v = 0.6 * v + 0.4 * (0.6 * v / r)  # partly towards the sphere of radius 0.6
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    base = np.zeros_like(v)
    for c in range(3):
        np.add.at(base, f[:, c], fn)
    base /= np.linalg.norm(base, axis=1, keepdims=True)
    # Tilt each normal by up to 25 degrees towards a random perpendicular direction.
    rng = np.random.default_rng(7)
    perp = np.cross(base, rng.normal(size=base.shape))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    angle = np.radians(rng.uniform(0.0, 25.0, len(v)))[:, None]
    n = np.cos(angle) * base + np.sin(angle) * perp
    return db.Scene(
        v, f, n,
        displacement={"type": "sum", "terms": [
            {"type": "scale", "factor": 0.5, "of": {"type": "sphere", "radius": 0.62}},
            {"type": "constant", "value": 0.01},
        ]},
        name="tilted-box",
    )


SCENES = {
    "ico0": lambda: db.scene("icosphere", subdivisions=0),
    "ico1": lambda: db.scene("icosphere", subdivisions=1),
    "tilted-box": tilted_box,
}


def rays_for(scene: db.Scene, n_random: int = 1500, seed: int = 0) -> db.Rays:
    """Camera rays over the scene plus seeded random rays from a sphere around it towards
    random points near the surface (many grazing)."""
    cam = scene.meta.get("camera") or Camera((0.4, -2.6, 1.0), (0, 0, 0)).as_dict()
    prim = Camera(**cam).rays(40, 40)
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n_random, 3))
    o *= 2.5 * scene.size / np.linalg.norm(o, axis=1, keepdims=True)
    target = scene.vertices[rng.integers(0, len(scene.vertices), n_random)]
    target = target * rng.uniform(0.7, 1.3, (n_random, 1))
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return db.Rays.make(np.vstack([prim.origins, o]), np.vstack([prim.directions, d]))


def compare(a, b, rays: db.Rays, size: float) -> dict[str, float]:
    """Agreement of two Hits (b the reference): fractions, then worst errors on common hits."""
    same_hit = a.hit == b.hit
    same_prim = a.prim == b.prim
    both = a.hit & b.hit & same_prim
    dt = np.abs(a.t[both] - b.t[both])
    cos = np.abs(np.einsum("ij,ij->i", rays.directions[both], b.normal[both]))
    cos /= np.linalg.norm(rays.directions[both], axis=1)
    steep = cos >= GRAZING_COS
    return {
        "hit": float(same_hit.mean()),
        "prim": float(same_prim.mean()),
        "common": int(both.sum()),
        "normal_dist": float((dt * cos).max(initial=0.0)) / size,
        "t_rel": float((dt / np.abs(b.t[both]))[steep].max(initial=0.0)),
        "bary": float(np.abs(a.bary[both] - b.bary[both])[steep].max(initial=0.0)),
        "normal": float(np.abs(a.normal[both] - b.normal[both]).max(initial=0.0)),
    }


def check_close(c: dict[str, float]) -> None:
    """The tolerances above, on a compare() result."""
    assert c["normal_dist"] <= NORMAL_TOL, c
    assert c["t_rel"] <= T_REL_TOL, c
    assert c["bary"] <= BARY_TOL, c


@pytest.fixture(scope="module", params=sorted(SCENES))
def scene_rays(request):
    scene = SCENES[request.param]()
    return scene, rays_for(scene)


@pytest.mark.parametrize("N", [1, 4, 16])
def test_pretess_equals_direct(scene_rays, N):
    scene, rays = scene_rays
    p = db.method("pretess", N=N, threads=2)
    p.prepare(scene)
    d = db.method("direct", N=N, threads=2)
    d.prepare(scene)
    a, b = p.trace(rays), d.trace(rays)
    c = compare(a, b, rays, scene.size)
    assert c["common"] > 0.3 * len(rays), c  # the rays do hit the surface
    assert c["hit"] >= AGREE and c["prim"] >= AGREE, c
    check_close(c)
    # Unit normals from float32 corners: within 1e-3 of direct's double normal.
    assert c["normal"] <= 1e-3, c
    assert np.allclose(np.linalg.norm(a.normal[a.hit], axis=1), 1.0, atol=1e-12)
    assert np.all(a.normal[~a.hit] == 0) and np.all(np.isinf(a.t[~a.hit]))


@pytest.mark.parametrize("N", [1, 2, 3])
def test_pretess_matches_brute_force(N):
    scene = tilted_box()
    rays = rays_for(scene, n_random=300, seed=3)
    tris, face_of, _ = micro_mesh(scene, N)
    t_ref, idx = brute_force(tris, rays.origins, rays.directions)
    prim_ref = np.where(idx >= 0, face_of[np.maximum(idx, 0)], -1)
    p = db.method("pretess", N=N, threads=1)
    p.prepare(scene)
    h = p.trace(rays)
    assert (h.hit == (prim_ref >= 0)).mean() >= AGREE
    assert (h.prim == prim_ref).mean() >= AGREE
    both = h.hit & (h.prim == prim_ref)
    assert both.sum() > 0.3 * len(rays)
    dt = np.abs(h.t[both] - t_ref[both])
    cos = np.abs(np.einsum("ij,ij->i", rays.directions[both], h.normal[both]))
    assert np.max(dt * cos) <= NORMAL_TOL * scene.size
    steep = cos >= GRAZING_COS
    assert np.max((dt / t_ref[both])[steep]) <= T_REL_TOL


@pytest.mark.parametrize("N", [1, 2, 5, 8])
@pytest.mark.parametrize("name", ["ico1", "tilted-box"])
def test_welded_vertex_count_and_watertight(name, N):
    scene = SCENES[name]()
    V, F = len(scene.vertices), scene.num_faces
    E = len(trimesh.Trimesh(scene.vertices, scene.faces, process=False).edges_unique)
    levels = np.full(F, N, np.int32)
    tess = _pretess.tessellate(scene.core, N=levels, threads=2)
    v, idx = tess["vertices"], tess["indices"]
    assert v.dtype == np.float32 and idx.dtype == np.int32
    assert len(v) == V + E * (N - 1) + F * (N - 1) * (N - 2) // 2
    assert len(idx) == F * N * N
    np.testing.assert_array_equal(tess["face_offset"], np.arange(F + 1) * N * N)
    # Every vertex is used and no two share a position: the weld is complete.
    assert len(np.unique(idx)) == len(v)
    assert len(np.unique(v, axis=0)) == len(v)
    m = trimesh.Trimesh(v.astype(np.float64), idx, process=False)
    assert m.is_watertight and m.is_winding_consistent
    # Winding like the base faces: outward normals enclose a positive volume.
    assert m.volume > 0


def test_per_face_levels():
    scene = db.scene("icosphere", subdivisions=0)
    F = scene.num_faces
    rays = rays_for(scene, n_random=500)
    # An array of equal levels is the same configuration as the integer.
    a = db.method("pretess", N=np.full(F, 6), threads=2)
    a.prepare(scene)
    b = db.method("pretess", N=6, threads=2)
    b.prepare(scene)
    ha, hb = a.trace(rays), b.trace(rays)
    np.testing.assert_array_equal(ha.prim, hb.prim)
    np.testing.assert_array_equal(ha.t, hb.t)
    # Mixed levels: N_f^2 triangles per face; edges between unequal levels are not welded.
    levels = np.random.default_rng(1).integers(2, 5, F).astype(np.int32)
    tess = _pretess.tessellate(scene.core, N=levels, threads=2)
    assert len(tess["indices"]) == int(np.sum(levels.astype(np.int64) ** 2))
    edges: dict[tuple[int, int], list[int]] = {}
    for f, tri in enumerate(scene.faces):
        for e in range(3):
            a0, a1 = int(tri[e]), int(tri[(e + 1) % 3])
            edges.setdefault((min(a0, a1), max(a0, a1)), []).append(int(levels[f]))
    edge_pts = sum((ls[0] - 1) if ls[0] == ls[1] else (ls[0] - 1) + (ls[1] - 1)
                   for ls in edges.values())
    interior = int(np.sum((levels - 1) * (levels - 2) // 2))
    assert len(tess["vertices"]) == len(scene.vertices) + edge_pts + interior
    m = db.method("pretess", N=levels, threads=2)
    m.prepare(scene)
    h = m.trace(rays)
    hit = h.hit
    assert hit.mean() > 0.3
    # direct at the same per-face levels intersects the same (unwelded at level changes) grid.
    d = db.method("direct", N=levels, threads=2)
    d.prepare(scene)
    c = compare(h, d.trace(rays), rays, scene.size)
    assert c["hit"] >= AGREE and c["prim"] >= AGREE, c
    check_close(c)
    # The base barycentrics of each hit lie in its base triangle.
    b, c = h.bary[hit, 0], h.bary[hit, 1]
    assert np.all(b >= -1e-6) and np.all(c >= -1e-6) and np.all(b + c <= 1 + 1e-6)


def test_t_range_matches_direct():
    scene = db.scene("icosphere", subdivisions=1)
    rays = rays_for(scene, n_random=800, seed=5)
    p = db.method("pretess", N=8, threads=2)
    p.prepare(scene)
    d = db.method("direct", N=8, threads=2)
    d.prepare(scene)
    first = d.trace(rays)
    # Start every ray just past its first hit (finding the far side of the sphere), and cap
    # others short of the surface (finding nothing).
    t_min = np.where(first.hit, first.t + 1e-3, 0.0)
    t_max = np.where(first.hit, np.inf, 1.0)
    a = p.trace(rays.origins, rays.directions, t_min, t_max)
    b = d.trace(rays.origins, rays.directions, t_min, t_max)
    c = compare(a, b, rays, scene.size)
    assert c["hit"] >= AGREE and c["prim"] >= AGREE, c
    check_close(c)
    assert np.all(a.t[a.hit] >= t_min[a.hit]) and np.all(a.t[a.hit] <= t_max[a.hit])
    # A short t_max cuts every hit.
    short = p.trace(rays.origins, rays.directions, 0.0, 0.5)
    assert not short.hit.any()
    with pytest.raises(ValueError, match="t_min"):
        p.trace(rays.origins[:2], rays.directions[:2], -np.inf, np.inf)


def test_threads_identical():
    scene = tilted_box()
    rays = rays_for(scene, n_random=40000, seed=2)  # several embreex chunks
    out = []
    for threads in (1, 2):
        m = db.method("pretess", N=5, threads=threads)
        m.prepare(scene)
        out.append(m.trace(rays))
    for field in ("t", "prim", "bary", "normal"):
        np.testing.assert_array_equal(getattr(out[0], field), getattr(out[1], field))


def test_memory_bytes_and_build_stats():
    scene = db.scene("icosphere", subdivisions=0)
    m = db.method("pretess", N=8)
    assert m.memory_bytes() == 0
    st = m.prepare(scene)
    nt, nv = 20 * 64, 12 + 30 * 7 + 20 * 21
    assert st.micro_triangles == nt and st.extra["micro_vertices"] == nv
    core = m._core.memory_bytes()
    expect = (nv * pretess_method.EMBREE_VERTEX_BYTES
              + nt * (pretess_method.EMBREE_TRIANGLE_BYTES + pretess_method.BVH_BYTES_PER_TRI)
              + 20 * 4 + core)
    # The core holds the base scene, face_offset and (refine_t) the double points (24 B per
    # vertex) and the vertex layout.
    refine = st.extra["refine_bytes"]
    assert nv * pretess_method.REFINE_BYTES_PER_VERTEX <= refine < nv * 24 + 10_000
    assert 21 * 8 + refine < core < 21 * 8 + refine + 10_000
    assert m.memory_bytes() == st.memory_bytes == expect
    # Without refine_t nothing of the refinement is held.
    fast = db.method("pretess", N=8, refine_t=False)
    st_fast = fast.prepare(scene)
    assert st_fast.extra["refine_bytes"] == 0
    assert fast.memory_bytes() == expect - refine
    assert st.extra["bvh_build_s"] >= 0 and st.build_s >= st.extra["tessellate_s"]
    # The lazy BVH build happened inside prepare, not in the first trace.
    assert m._embree.is_committed


def _rss() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize()


def test_memory_guard_refuses_quickly_without_allocating():
    scene = db.scene("icosphere", subdivisions=2)
    m = db.method("pretess", N=32_767)  # 3.4e11 micro-triangles (N's largest valid level)
    rss0, peak0 = _rss(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    with pytest.raises(PretessMemoryError) as err:
        m.prepare(scene)
    elapsed = time.perf_counter() - t0
    msg = str(err.value)
    assert isinstance(err.value, MemoryError)
    assert "direct" in msg and "available" in msg
    need = pretess_method.estimate_bytes(np.full(scene.num_faces, 32_767, np.int32),
                                         len(scene.vertices))
    assert f"{need:,} bytes" in msg
    assert elapsed < 0.5, elapsed  # a generous bound on an O(F) check, not a benchmark
    # Nothing proportional to the request was allocated (1 MiB slack for Python itself).
    assert _rss() - rss0 < 2**20
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak0 < 1024
    assert m.scene is None and m.memory_bytes() == 0


def test_memory_guard_uses_available_memory(monkeypatch):
    scene = db.scene("icosphere", subdivisions=0)
    levels = np.full(scene.num_faces, 16, np.int32)
    need = pretess_method.estimate_bytes(levels, len(scene.vertices))
    monkeypatch.setattr(pretess_method, "available_bytes", lambda: need - 1)
    with pytest.raises(PretessMemoryError, match=f"{need - 1:,} bytes"):
        db.method("pretess", N=16).prepare(scene)
    monkeypatch.setattr(pretess_method, "available_bytes", lambda: need)
    assert db.method("pretess", N=16).prepare(scene).micro_triangles == 20 * 256


def test_available_bytes_is_positive():
    assert pretess_method.available_bytes() > 0


def test_bad_parameters():
    with pytest.raises(ValueError, match="N"):
        db.method("pretess", N=0)
    with pytest.raises(ValueError, match="unknown"):
        db.method("pretess", M=3)
    with pytest.raises(ValueError, match="per-face"):
        db.method("pretess", N=np.full(3, 2)).prepare(db.scene("icosphere"))
    with pytest.raises(RuntimeError, match="prepare"):
        db.method("pretess").trace(np.zeros((1, 3)), np.ones((1, 3)))


@pytest.mark.parametrize("name", ["ico1", "tilted-box"])
def test_refined_hits_equal_direct_bitwise(name):
    """refine_t (the default): each hit is recomputed in double on the micro-triangle Embree
    names, with the watertight test's arithmetic, so on common hits t and the normal are
    direct's bit for bit and the barycentrics to rounding (measured max 2.2e-16)."""
    scene = SCENES[name]()
    rays = rays_for(scene, n_random=3000, seed=9)
    p = db.method("pretess", N=8, threads=2)
    p.prepare(scene)
    d = db.method("direct", N=8, threads=2)
    d.prepare(scene)
    a, b = p.trace(rays), d.trace(rays)
    both = a.hit & b.hit & (a.prim == b.prim)
    assert both.sum() > 0.3 * len(rays)
    np.testing.assert_array_equal(a.t[both], b.t[both])
    np.testing.assert_array_equal(a.normal[both], b.normal[both])
    assert np.abs(a.bary[both] - b.bary[both]).max() <= 1e-14


def test_refine_t_false_keeps_embree_t_and_the_interval():
    scene = SCENES["tilted-box"]()
    rays = rays_for(scene, n_random=2000, seed=4)
    exact = db.method("pretess", N=6, threads=2)
    exact.prepare(scene)
    fast = db.method("pretess", N=6, threads=2, refine_t=False)
    fast.prepare(scene)
    assert fast.config()["refine_t"] is False
    a, b = exact.trace(rays), fast.trace(rays)
    c = compare(b, a, rays, scene.size)
    assert c["hit"] >= AGREE and c["prim"] >= AGREE, c
    check_close(c)
    assert (a.t[a.hit & b.hit] != b.t[a.hit & b.hit]).any()  # float32 t really is kept
    # Embree's Ng, normalised in the decode (a float estimate and a Newton step in double).
    assert np.allclose(np.linalg.norm(b.normal[b.hit], axis=1), 1.0, rtol=0, atol=1e-13)
    assert np.all(b.normal[~b.hit] == 0)
    # The closed interval holds bitwise on Embree's t too: t_max = t* keeps the hit, t_max
    # just below drops it.
    hit = b.hit
    same = fast.trace(rays.origins, rays.directions, None, np.where(hit, b.t, np.inf))
    np.testing.assert_array_equal(same.t, b.t)
    below = fast.trace(rays.origins, rays.directions, None,
                       np.where(hit, b.t * (1 - 1e-12), np.inf))
    assert not below.hit[hit].any()
    with pytest.raises(ValueError, match="refine_t"):
        db.method("pretess", refine_t=1)


@pytest.mark.xfail(strict=True, reason="Embree 4 (embreex 4.4, robust flag on) misses a ray "
                   "through the shared vertex of a closed welded fan: its triangle test is not "
                   "watertight (harness/tools/embree_leak_repro.py); a property of the baseline, "
                   "measured by `dispbench leaks` (rays through the grid vertices)")
def test_embree_is_watertight_at_a_shared_vertex():
    from dispbench.harness.tools import embree_leak_repro as repro

    v, tri = repro.fan()
    o, d = np.zeros(3), v[repro.CENTRE].astype(np.float64)
    assert len(repro.watertight_hits(v, tri, o, d)) == 6  # the ray does meet the fan
    assert repro.embree_hit(v, tri, o, d) >= 0


def test_centre_rays_through_the_welded_grid_points():
    """The level-23 icosphere: every shared grid point is one welded vertex (shared index,
    bitwise one float32 point), so rays from the centre through base-edge grid points and
    micro-edge midpoints all hit; through all vertices, Embree misses a few (the xfail above),
    and the count is what the leak benchmark reports."""
    scene = db.scene("icosphere")
    N = 23
    tess = _pretess.tessellate(scene.core, N=np.full(20, N, np.int32), threads=2)
    V, idx = tess["vertices"], tess["indices"]
    n_edge = 12 + 30 * (N - 1)
    edges = np.unique(np.sort(np.concatenate([idx[:, [0, 1]], idx[:, [1, 2]], idx[:, [2, 0]]]),
                              axis=1), axis=0)
    on_base = edges[(edges < n_edge).all(axis=1)]
    mid = 0.5 * (V[on_base[:, 0]].astype(np.float64) + V[on_base[:, 1]])
    m = db.method("pretess", N=N, threads=2)
    m.prepare(scene)
    for targets in (V[:n_edge].astype(np.float64), mid):
        assert m.trace(np.zeros_like(targets), targets).hit.all()
    misses = int((~m.trace(np.zeros((len(V), 3)), V.astype(np.float64)).hit).sum())
    assert misses <= 0.01 * len(V), misses  # measured: 24 of 5,292 (Embree; see above)


# --- The float32 frame (issue 21): scale, position and far origins ---------------------------

def _sphere_scene(scale: float, offset: float = 0.0) -> db.Scene:
    """The icosphere displaced onto the sphere of radius ``scale`` about ``offset`` (x)."""
    ico = db.scene("icosphere")
    shift = np.array([offset, 0.0, 0.0])
    return db.Scene(ico.vertices * scale + shift, ico.faces, ico.normals,
                    displacement={"type": "sphere", "radius": scale,
                                  "center": list(shift)} if offset else
                    {"type": "sphere", "radius": scale})


def _frame_rays(scene_scale: float, offset: float, n: int = 400, seed: int = 11) -> db.Rays:
    """Seeded rays from 3 scene radii away towards points near the sphere (many hit)."""
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o *= 3.0 / np.linalg.norm(o, axis=1, keepdims=True)
    target = 0.8 * rng.normal(size=(n, 3))
    o = o * scene_scale + [offset, 0, 0]
    d = (target * scene_scale + [offset, 0, 0]) - o
    return db.Rays.make(o, d)


@pytest.mark.parametrize("scale", [1e-19, 1e-6, 1.0, 1e6, 1e15])
def test_frame_scene_scales(scale):
    """From 1e-19 to 1e15 the float32 image is the same (a power-of-two frame): hits agree
    with direct's, refined t and normal bitwise, Embree's own t to float32."""
    scene = _sphere_scene(scale)
    rays = _frame_rays(scale, 0.0)
    d = db.method("direct", N=8, threads=2)
    d.prepare(scene)
    ref = d.trace(rays)
    for refine in (True, False):
        p = db.method("pretess", N=8, threads=2, refine_t=refine)
        p.prepare(scene)
        h = p.trace(rays)
        assert ref.hit.mean() > 0.3
        assert (h.hit == ref.hit).mean() >= AGREE and (h.prim == ref.prim).mean() >= AGREE
        both = h.hit & ref.hit & (h.prim == ref.prim)
        if refine:
            np.testing.assert_array_equal(h.t[both], ref.t[both])
            np.testing.assert_array_equal(h.normal[both], ref.normal[both])
        else:
            assert np.max(np.abs(h.t[both] - ref.t[both]) / ref.t[both]) <= T_REL_TOL
    # The issue's reproducer: the near side of the sphere from [3s, .01s, 0] along -x.
    h = p.trace(np.array([[3 * scale, 0.01 * scale, 0.0]]), np.array([[-1.0, 0.0, 0.0]]))
    assert h.hit[0] and abs(h.t[0] / scale - 2.0009017) < 1e-5


def test_frame_scene_far_from_the_world_origin():
    """A unit sphere centred at x = 1e6: the frame is centred on it, so Embree's image keeps
    2^-24 of the scene's size (world float32 coordinates would be 1/16 apart there)."""
    scene = _sphere_scene(1.0, offset=1e6)
    rays = _frame_rays(1.0, 1e6)
    p = db.method("pretess", N=8, threads=2)
    p.prepare(scene)
    d = db.method("direct", N=8, threads=2)
    d.prepare(scene)
    a, b = p.trace(rays), d.trace(rays)
    assert b.hit.mean() > 0.3
    assert (a.hit == b.hit).mean() >= AGREE and (a.prim == b.prim).mean() >= AGREE
    both = a.hit & b.hit & (a.prim == b.prim)
    np.testing.assert_array_equal(a.t[both], b.t[both])


@pytest.mark.parametrize("distance", [1e3, 1e8, 1e10])
def test_frame_far_origins_hit_the_near_side(distance):
    """Origins far along +x (the issue: at 1e10 pretess returned the far side): the origin is
    moved along the ray to the scene in double (fma), so the near side is hit: t - X is the
    near side's -0.9991 to the resolution of a double t there (ulp(1e10) = 1.9e-6)."""
    scene = _sphere_scene(1.0)
    o, d = np.array([[distance, 0.01, 0.0]]), np.array([[-1.0, 0.0, 0.0]])
    near = -(1.0 - 0.5 * 0.01 ** 2)  # x of the sphere at y = 0.01 (a level-8 chord: < 1e-3)
    for refine in (True, False):
        p = db.method("pretess", N=8, threads=1, refine_t=refine)
        p.prepare(scene)
        h = p.trace(o, d)
        assert h.hit[0]
        assert abs((h.t[0] - distance) - near) < 2e-3
        assert h.normal[0, 0] > 0.99  # the outward normal of the near side
    # Random far rays against an oracle: direct traced from each ray's point at s = X - 3,
    # computed exactly (fractions) and rounded once, so near the scene. (direct from the far
    # origin itself names another base triangle for 6 % of these rays at 1e10: its double
    # S - o loses 2e-6 there.)
    from fractions import Fraction

    rng = np.random.default_rng(5)
    dirs = rng.normal(size=(200, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = -distance * dirs + 0.5 * rng.normal(size=(200, 3))
    s = distance - 3.0
    near_o = np.array([[float(Fraction(a) + Fraction(s) * Fraction(b))
                        for a, b in zip(o3, d3, strict=True)]
                       for o3, d3 in zip(origins, dirs, strict=True)])
    ref = db.method("direct", N=8, threads=2)
    ref.prepare(scene)
    h, oracle = p.trace(origins, dirs), ref.trace(near_o, dirs)
    assert oracle.hit.mean() > 0.3 and (h.prim == oracle.prim).mean() >= AGREE
    both = h.hit & oracle.hit
    assert np.max(np.abs(h.t[both] - (s + oracle.t[both]))) <= 8 * np.spacing(distance) + 1e-6


def test_frame_refuses_what_double_t_cannot_resolve():
    """At 1e15 from a unit sphere a double t resolves 0.125 (an eighth of the scene): refused
    with a ValueError naming the ray, not a far-side or shifted hit."""
    scene = _sphere_scene(1.0)
    p = db.method("pretess", N=8, threads=1)
    p.prepare(scene)
    o = np.array([[3.0, 0.01, 0.0], [1e15, 0.01, 0.0]])
    d = np.array([[-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"origins: ray 1 .*2\^-18"):
        p.trace(o, d)
    assert p.trace(o[:1], d[:1]).hit[0]


def test_frame_refuses_a_scene_its_float32_image_cannot_hold():
    """A unit sphere and a triangle 1e6 away: one frame spans 1e6, whose float32 ulp (0.03) merges
    the level-64 sphere's micro-triangles (0.016 apart); prepare refuses with a ValueError."""
    ico = db.scene("icosphere")
    nv = len(ico.vertices)
    v = np.vstack([ico.vertices, [[1e6, 0, 0], [1e6 + 1, 0, 0], [1e6, 1, 0]]])
    f = np.vstack([ico.faces, [[nv, nv + 1, nv + 2]]])
    n = np.vstack([ico.normals, [[0, 0, 1]] * 3])
    scene = db.Scene(v, f, n, displacement={"type": "constant", "value": 0.0})
    with pytest.raises(ValueError, match="float32 image"):
        db.method("pretess", N=64).prepare(scene)


def test_goals_suite_runs_the_overhead_tool():
    """The goals suite names the pretess-overhead benchmark (run by `dispbench bench`); an
    unknown tool is refused when the suite is read."""
    from dispbench.harness.suite import load_suite

    assert load_suite("goals").tools == ["pretess_overhead"]
    from dispbench.harness.suite import _tools

    with pytest.raises(ValueError, match="no tool 'nope'"):
        _tools(["nope"])
    with pytest.raises(ValueError, match="list of tool names"):
        _tools("pretess_overhead")


def test_overhead_tool_judges_on_the_median_of_paired_rounds():
    """The overhead benchmark's verdict reads each round's ratio (pretess's call over the
    bare call just before it), never one best time against another; a tiny case, one row
    per thread count, each with as many paired ratios as rounds."""
    from dispbench.harness.tools import pretess_overhead as po

    rows, parts = po.measure(3, (("icosphere", 4, "random", {"count": 200}),), (1, 2))
    assert [r["threads"] for r in rows] == [1, 2] and len(parts) == 1
    assert all(len(r["paired"]) == 3 and min(r["paired"]) > 0 for r in rows)
    text = po.report(rows, parts, 3)
    for r in rows:
        med = float(np.median(r["paired"]))
        assert f"| {med:.3f} ({min(r['paired']):.3f}-{max(r['paired']):.3f}) |" in text
