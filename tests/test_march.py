"""The ``march`` method: convergence to the limit surface, agreement with ``direct``,
watertightness from inside, exact oracles, determinism and parameter validation."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db

from brute import brute_force, micro_mesh


@pytest.fixture(scope="module")
def sphere() -> db.Scene:
    return db.scene("icosphere")


@pytest.fixture(scope="module")
def camera_rays(sphere: db.Scene) -> db.Rays:
    return db.Camera(**sphere.meta["camera"]).rays(64, 64)


def _march(scene: db.Scene, **params) -> db.Method:
    m = db.method("march", **params)
    m.prepare(scene)
    return m


def _radial_error(hits: db.Hits, rays: db.Rays) -> np.ndarray:
    p = hits.points(rays)[hits.hit]
    return np.abs(np.linalg.norm(p, axis=1) - 1.0)


def test_converges_to_the_sphere_at_second_order(sphere, camera_rays):
    # refine=0 reports the linear interpolation of g = h_x - h between the two samples that
    # straddle the surface: its error is O(step^2), so halving the step (doubling N) should
    # divide the mean radial error by about 4. Measured on these rays: mean error 3.3e-3,
    # 7.7e-4, 1.9e-4, 4.8e-5, 1.2e-5 at N = 4, 8, 16, 32, 64, a fitted rate of 2.03.
    Ns = np.array([4, 8, 16, 32, 64])
    err = []
    for N in Ns:
        h = _march(sphere, N=int(N), refine=0, threads=1).trace(camera_rays)
        err.append(_radial_error(h, camera_rays).mean())
    err = np.array(err)
    assert np.all(np.diff(err) < 0), err
    rate = -np.polyfit(np.log(Ns), np.log(err), 1)[0]
    assert 1.8 < rate < 2.2, (rate, err)


def test_refinement_reaches_rounding_level(sphere, camera_rays):
    # With the default 8 Illinois iterations the root is found to rounding once the bracket
    # (one step) is small: measured mean 7e-16, max 3.4e-14 at N = 16 and 7.9e-15 at N = 64
    # (the max is at grazing rays, where g changes slowly along the ray). The bound leaves
    # about 30x headroom on the max.
    for N in (16, 64):
        h = _march(sphere, N=N, threads=1).trace(camera_rays)
        e = _radial_error(h, camera_rays)
        assert e.mean() < 1e-14 and e.max() < 1e-12, (N, e.mean(), e.max())
        # The normal of the limit surface is radial; central differences give it to ~1e-10.
        p = h.points(camera_rays)[h.hit]
        cos = np.einsum("ij,ij->i", h.normal[h.hit], p / np.linalg.norm(p, axis=1)[:, None])
        assert np.all(cos > 1 - 1e-9)
        assert np.allclose(np.linalg.norm(h.normal[h.hit], axis=1), 1.0)


def test_rays_from_the_centre_all_hit(sphere):
    # The sphere is closed: every ray leaving its centre must cross it, even at N = 1 where
    # one step spans a whole face, and even through edges and vertices of the base mesh.
    rng = np.random.default_rng(7)
    d = rng.normal(size=(4000, 3))
    d = np.concatenate([d, sphere.vertices, sphere.vertices[sphere.faces].mean(axis=1)])
    o = np.zeros_like(d)
    for N in (1, 3, 16):
        h = _march(sphere, N=N, threads=1).trace(o, d)
        assert h.hit.all(), (N, int((~h.hit).sum()))
        assert _radial_error(h, db.Rays.make(o, d)).max() < 1e-9
        assert h.stats["unbracketed"] == 0 and h.stats["fallbacks"] == 0


def test_rays_aimed_at_base_edges_and_vertices_hit_there(sphere):
    # Neighbouring faces compute their shared shell side independently; before the intervals
    # were padded to overlap, 20% of these rays slipped through the few-ulp gap at the seam and
    # hit the far side. Targets: points of the sphere over base edges, and the base vertices,
    # seen from the camera at incidence cos > 0.2 (no silhouette grazing), so t = 1 exactly.
    rng = np.random.default_rng(11)
    V, F = sphere.vertices, sphere.faces
    k = 3000
    f, e, u = rng.integers(0, len(F), k), rng.integers(0, 3, k), rng.random((k, 1))
    P = V[F[f, e]] * u + V[F[f, (e + 1) % 3]] * (1 - u)
    P = np.concatenate([P / np.linalg.norm(P, axis=1, keepdims=True), V])
    eye = np.asarray(sphere.meta["camera"]["eye"])
    d = P - eye
    front = -np.einsum("ij,ij->i", P, d) / np.linalg.norm(d, axis=1) > 0.2
    o, d = np.broadcast_to(eye, d.shape)[front], d[front]
    assert len(d) > 500
    for N in (1, 16):
        h = _march(sphere, N=N, threads=1).trace(o, d)
        assert h.hit.all(), (N, int((~h.hit).sum()))
        assert np.abs(h.t - 1).max() < 1e-9, (N, np.abs(h.t - 1).max())
        assert h.stats["rejected"] == 0


def test_agrees_with_direct_at_high_N(sphere, camera_rays):
    # march samples the limit surface (the exact sphere), direct the level-N micro-surface
    # (inscribed flat cells), so near the silhouette a ray can graze one and miss the other:
    # 100% agreement is not expected. Measured at N = 64 on these rays: 100% hit agreement and
    # the same base triangle, max |dt| 2.1e-3 (at the silhouette); on 96x96 rays 100% and
    # 99.98% (the rest hit on a shared edge, where either face is right).
    N = 64
    d = db.method("direct", N=N, threads=1)
    d.prepare(sphere)
    hd = d.trace(camera_rays)
    hm = _march(sphere, N=N, threads=1).trace(camera_rays)
    assert (hd.hit == hm.hit).mean() >= 0.99
    both = hd.hit & hm.hit
    assert (hd.prim[both] == hm.prim[both]).mean() >= 0.99
    # Every micro-triangle is inscribed in the sphere (its corners are on it), so from outside
    # direct hits at or behind march's point, by at most the deepest cell sag over cos(angle of
    # incidence). Sag of a flat cell with circumradius rc inside the unit sphere: 1 - sqrt(1 -
    # rc^2). Checked on rays meeting the sphere at cos > 0.5, where the bound stays finite.
    tris, _, _ = micro_mesh(sphere, N)
    a, b, c = (np.linalg.norm(tris[:, i] - tris[:, j], axis=1) for i, j in [(1, 2), (2, 0),
                                                                          (0, 1)])
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]),
                                axis=1)
    rc = a * b * c / (4 * area)
    sag = float(np.max(1 - np.sqrt(1 - rc**2)))
    p = hm.points(camera_rays)[both]
    cos = np.abs(np.einsum("ij,ij->i", camera_rays.directions[both], p))
    dt = hd.t[both] - hm.t[both]
    assert np.all(dt >= -1e-12)
    near = cos > 0.5
    assert near.sum() > 0.6 * both.sum()  # 73% of these hits
    assert np.all(dt[near] <= sag / cos[near] * (1 + 1e-6)), (dt[near].max(), sag)


def test_constant_displacement_is_the_flat_offset_triangle():
    # Constant h = c: the surface is exactly the flat triangles p_i + c n_i (an oracle for
    # any mesh). Here with normals tilted by about 15 degrees and scaled by 0.8-1.2, so that
    # the shell's sides are genuinely bilinear: brute force over those triangles.
    base = db.scene("icosphere", subdivisions=1)
    rng = np.random.default_rng(5)
    nrm = base.normals + rng.normal(size=base.normals.shape) * 0.25
    nrm *= rng.uniform(0.8, 1.2, size=(len(nrm), 1)) / np.linalg.norm(nrm, axis=1, keepdims=True)
    scene = db.Scene(base.vertices, base.faces, nrm,
                     displacement={"type": "constant", "value": 0.2})
    o = rng.normal(size=(1500, 3)) * 0.2 + np.array([0.0, -3.0, 0.4])
    target = rng.normal(size=(1500, 3)) * 0.7
    d = target - o
    tris, face_of, _ = micro_mesh(scene, 1)
    t_ref, tri = brute_force(tris, o, d)
    h = _march(scene, N=2, threads=1).trace(o, d)
    ref_hit = np.isfinite(t_ref)
    # Rays within rounding of a shared edge could go either way; none are expected here.
    assert (h.hit == ref_hit).mean() >= 0.999
    both = h.hit & ref_hit
    assert both.sum() > 500
    assert np.allclose(h.t[both], t_ref[both], rtol=1e-9, atol=1e-12)
    assert (h.prim[both] == face_of[tri[both]]).mean() >= 0.999


def test_no_steps_outside_shells(sphere):
    # Rays that pass beside the sphere's shell boxes take no step and enter no shell.
    o = np.array([[5.0, 0.0, 0.0], [0.0, 5.0, 3.0]])
    d = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    h = _march(sphere, N=16, threads=1).trace(o, d)
    assert not h.hit.any()
    assert np.all(h.counters["steps"] == 0) and np.all(h.counters["shells"] == 0)


def test_step_is_one_cell_and_step_overrides_N(sphere, camera_rays):
    # Steps per ray scale with N (one cell width per step) ...
    s16 = _march(sphere, N=16, threads=1).trace(camera_rays).counters["steps"].mean()
    s64 = _march(sphere, N=64, threads=1).trace(camera_rays).counters["steps"].mean()
    assert 2.5 < s64 / s16 < 4.0  # < 4: entry and exit samples are paid at every N
    # ... and an absolute step makes N irrelevant.
    a = _march(sphere, N=2, step=0.01, threads=1).trace(camera_rays)
    b = _march(sphere, N=50, step=0.01, threads=1).trace(camera_rays)
    assert np.array_equal(a.t, b.t) and np.array_equal(a.counters["steps"],
                                                       b.counters["steps"])
    # A ray's step is in world units: scaling its direction leaves the hit point unchanged.
    c = _march(sphere, N=2, step=0.01, threads=1, refine=0).trace(
        camera_rays.origins, 3.0 * camera_rays.directions)
    a0 = _march(sphere, N=2, step=0.01, threads=1, refine=0).trace(camera_rays)
    assert np.allclose(c.t * 3.0, a0.t, rtol=1e-12)


def test_per_face_levels(sphere, camera_rays):
    F = sphere.num_faces
    same = _march(sphere, N=np.full(F, 8), threads=1).trace(camera_rays)
    ref = _march(sphere, N=8, threads=1).trace(camera_rays)
    assert np.array_equal(same.t, ref.t)
    # Alternating levels: each face marches with its own step, so the rays cost between the
    # uniform coarse and fine marches, and every hit is still on the sphere.
    mixed = np.where(np.arange(F) % 2 == 0, 4, 32)
    h = _march(sphere, N=mixed, threads=1).trace(camera_rays)
    lo = _march(sphere, N=4, threads=1).trace(camera_rays).counters["steps"].sum()
    hi = _march(sphere, N=32, threads=1).trace(camera_rays).counters["steps"].sum()
    assert lo < h.counters["steps"].sum() < hi
    assert h.hit.sum() > 0.95 * ref.hit.sum()
    # 1e-8: the 8 secant steps' residual depends on where the samples fall, which moves with
    # the shell bounds (3.9e-9 with the tight bounds of the branch and bound).
    assert _radial_error(h, camera_rays).max() < 1e-8
    with pytest.raises(ValueError, match="N"):
        _march(sphere, N=np.full(F - 1, 8))


def test_threads_give_identical_results(sphere, camera_rays):
    a = _march(sphere, N=16, threads=1, jitter=True, seed=5).trace(camera_rays)
    b = _march(sphere, N=16, threads=2, jitter=True, seed=5).trace(camera_rays)
    for x, y in [(a.t, b.t), (a.prim, b.prim), (a.bary, b.bary), (a.normal, b.normal),
                 (a.counters["steps"], b.counters["steps"])]:
        assert np.array_equal(x, y)


def test_seeded_jitter_is_deterministic(sphere, camera_rays):
    a = _march(sphere, N=8, refine=0, jitter=True, seed=1, threads=1).trace(camera_rays)
    b = _march(sphere, N=8, refine=0, jitter=True, seed=1, threads=1).trace(camera_rays)
    c = _march(sphere, N=8, refine=0, jitter=True, seed=2, threads=1).trace(camera_rays)
    plain = _march(sphere, N=8, refine=0, threads=1).trace(camera_rays)
    assert np.array_equal(a.t, b.t) and np.array_equal(a.counters["steps"],
                                                       b.counters["steps"])
    both = a.hit & c.hit
    assert not np.array_equal(a.t[both], c.t[both])  # another seed moves the samples
    assert not np.array_equal(a.t[both], plain.t[both])
    # Jitter changes where the samples fall, not what is hit: still the sphere.
    j = _march(sphere, N=8, jitter=True, seed=1, threads=1).trace(camera_rays)
    assert _radial_error(j, camera_rays).max() < 1e-9


def test_hits_contract(sphere, camera_rays):
    h = _march(sphere, N=8, threads=1).trace(camera_rays)
    n = len(camera_rays)
    assert h.t.dtype == np.float64 and h.t.shape == (n,)
    assert h.prim.dtype == np.int32 and h.bary.shape == (n, 2) and h.normal.shape == (n, 3)
    assert np.all(np.isinf(h.t[~h.hit])) and np.all(h.normal[~h.hit] == 0)
    for k in ("steps", "evals", "shells"):
        assert h.counters[k].dtype == np.int32 and h.counters[k].shape == (n,)
    assert np.all(h.counters["evals"] >= h.counters["steps"])
    # Base barycentrics are inside the face (to the domain tolerance).
    b = h.bary[h.hit]
    assert np.all(b >= -1e-9) and np.all(b.sum(axis=1) <= 1 + 1e-9)


def test_memory_is_base_mesh_plus_bvh(sphere):
    m = _march(sphere, N=64)
    d = db.method("direct", N=64)
    d.prepare(sphere)
    assert m.memory_bytes() == d.memory_bytes()
    assert m.memory_bytes() >= sphere.memory_bytes()


@pytest.mark.parametrize("params, field", [
    ({"N": 0}, "N"),
    ({"N": 2.5}, "N"),
    ({"step": 0.0}, "step"),
    ({"step": -1.0}, "step"),
    ({"step": float("nan")}, "step"),
    ({"step": float("inf")}, "step"),
    ({"step": "0.1"}, "step"),
    ({"step": True}, "step"),
    ({"refine": -1}, "refine"),
    ({"refine": 2.0}, "refine"),
    ({"refine": True}, "refine"),
    ({"jitter": 1}, "jitter"),
    ({"jitter": "yes"}, "jitter"),
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
    ({"seed": 1 << 64}, "seed"),
    ({"threads": -1}, "threads"),
    ({"stride": 3}, "unknown"),
])
def test_bad_parameters_raise(params, field):
    with pytest.raises(ValueError, match=field):
        db.method("march", **params)


def test_trace_before_prepare_raises():
    with pytest.raises(RuntimeError, match="prepare"):
        db.method("march").trace(np.zeros((1, 3)), np.ones((1, 3)))


def test_t_range_is_respected(sphere, camera_rays):
    # t_max just short of the first hit gives a miss; t_min just past it gives the far side of
    # the sphere, which is the ray's second analytic intersection (the march starts inside a
    # shell there: its first sample is at t_min, not at the shell's entry).
    m = _march(sphere, N=16, threads=1)
    first = m.trace(camera_rays)
    idx = np.flatnonzero(first.hit)
    sub = camera_rays.subset(idx)
    t1 = first.t[idx]
    short = m.trace(sub.origins, sub.directions, t_max=t1 * (1 - 1e-9))
    assert not short.hit.any()
    far = m.trace(sub.origins, sub.directions, t_min=t1 * (1 + 1e-9))
    o, d = sub.origins, sub.directions  # unit directions
    b = np.einsum("ij,ij->i", o, d)
    t2 = -b + np.sqrt(b * b - (np.einsum("ij,ij->i", o, o) - 1))
    assert far.hit.all()
    assert np.allclose(far.t, t2, rtol=0, atol=1e-9)
