"""The direct column traversal against independent references."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db

from brute import brute_force, micro_mesh
from conftest import assert_clean_walk, inside_rays, sphere_rays
from meshes import tilted_icosphere, wavy_sheet


def _scenes():
    return {
        "icosphere-s0": lambda: db.scene("icosphere"),
        "icosphere-s1": lambda: db.scene("icosphere", subdivisions=1),
        "tilted-icosphere": tilted_icosphere,
        "wavy-sheet": wavy_sheet,
    }


def _rays(scene: db.Scene, kind: str, seed: int):
    if kind == "camera":
        cam = db.Camera(eye=(0.4, -3.0, 1.6), target=(0.0, 0.0, 0.0), fov_deg=45)
        r = cam.rays(40, 30)
        return r.origins, r.directions
    # Random rays, half of them grazing (aimed at points near the surface, far away).
    o, d = sphere_rays(1200, seed)
    return o, d


def _direct_matches_brute_force(scene: db.Scene, N: int, o: np.ndarray, d: np.ndarray,
                                min_hit_fraction: float):
    """Traces with direct (2 threads) and asserts the brute force's hit/miss, base face and t
    (to 1e-9 relative: both are double precision, only rounding differs); returns the hits
    and the mask of rays both hit."""
    tris, face_of, _ = micro_mesh(scene, N)
    t_ref, i_ref = brute_force(tris, o, d)
    m = db.method("direct", N=N, threads=2)
    m.prepare(scene)
    h = m.trace(o, d)
    assert_clean_walk(h)
    ref = np.isfinite(t_ref)
    assert ref.sum() > min_hit_fraction * len(o)
    np.testing.assert_array_equal(h.hit, ref)
    np.testing.assert_array_equal(h.prim[ref], face_of[i_ref[ref]])
    np.testing.assert_allclose(h.t[ref], t_ref[ref], rtol=1e-9)
    return h, ref & h.hit


@pytest.mark.parametrize("scene_name", list(_scenes()))
@pytest.mark.parametrize("N", [1, 2, 3, 8, 17])
@pytest.mark.parametrize("kind", ["random", "camera"])
def test_direct_equals_brute_force(scene_name, N, kind, rng_seed):
    """Same first hit as brute force over all level-N micro-triangles: hit/miss, base face
    and t to 1e-9 relative (both are double precision; only rounding differs)."""
    scene = _scenes()[scene_name]()
    o, d = _rays(scene, kind, rng_seed + N)
    h, both = _direct_matches_brute_force(scene, N, o, d, min_hit_fraction=0.2)
    # Reported base barycentrics put the hit on the micro-triangle's base point.
    b = h.bary[both]
    assert np.all(b >= -1e-9) and np.all(b.sum(axis=1) <= 1 + 1e-9)
    np.testing.assert_allclose(np.linalg.norm(h.normal[both], axis=1), 1.0, atol=1e-9)


@pytest.mark.parametrize("N", [1, 2, 5, 16, 64])
@pytest.mark.parametrize("c", [-0.1, 0.0, 0.07])
def test_constant_displacement_is_the_flat_offset_mesh(N, c, rng_seed):
    """h = c: the micro-surface is exactly the flat triangles p_i + c n_i at every N."""
    base = tilted_icosphere()
    scene = db.Scene(base.vertices, base.faces, base.normals,
                     displacement={"type": "constant", "value": c})
    o, d = sphere_rays(2000, rng_seed)
    S = (scene.vertices + c * scene.normals)[scene.faces]
    t_ref, i_ref = brute_force(S, o, d)
    m = db.method("direct", N=N, threads=2)
    m.prepare(scene)
    h = m.trace(o, d)
    assert_clean_walk(h)
    np.testing.assert_array_equal(h.hit, np.isfinite(t_ref))
    both = h.hit
    np.testing.assert_array_equal(h.prim[both], i_ref[both])
    np.testing.assert_allclose(h.t[both], t_ref[both], rtol=1e-9)
    # The normal is the flat offset triangle's normal, whatever the cell.
    fn = np.cross(S[:, 1] - S[:, 0], S[:, 2] - S[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    np.testing.assert_allclose(h.normal[both], fn[h.prim[both]], atol=1e-9)


@pytest.mark.parametrize("N", [1, 4, 100, 1000])
def test_watertight_from_inside(N, rng_seed):
    """10^5 rays from inside the closed displaced icosphere never miss (half from the
    centre, half from random interior points, so most are not radial)."""
    scene = db.scene("icosphere")
    n = 100_000
    o, d = inside_rays(n, rng_seed + N)
    m = db.method("direct", N=N, threads=2)
    m.prepare(scene)
    h = m.trace(o, d)
    assert_clean_walk(h)
    assert h.hit.all(), f"{(~h.hit).sum()} of {n} rays leaked at N={N}"


def test_hit_points_converge_to_the_sphere_at_second_order(rng_seed):
    """The level-N micro-surface approaches the unit sphere as O(1/N^2): the fitted log-log
    slope of the worst radial error over N = 4..64 is about -2."""
    scene = db.scene("icosphere")
    o, d = sphere_rays(20_000, rng_seed, spread=0.5)
    Ns = np.array([4, 8, 16, 32, 64])
    err = []
    for N in Ns:
        m = db.method("direct", N=int(N), threads=2)
        m.prepare(scene)
        h = m.trace(o, d)
        assert_clean_walk(h)
        p = h.points(db.Rays.make(o, d))[h.hit]
        err.append(np.abs(np.linalg.norm(p, axis=1) - 1.0).max())
    slope = np.polyfit(np.log(Ns), np.log(err), 1)[0]
    assert -2.2 < slope < -1.8, (slope, err)
    assert all(a > b for a, b in zip(err, err[1:], strict=False))


def test_t_range_is_respected(rng_seed):
    """Hits lie in [t_min, t_max]; a t_max before the first hit gives a miss; a t_min past
    the first hit finds the far side."""
    scene = db.scene("icosphere")
    m = db.method("direct", N=8, threads=1)
    m.prepare(scene)
    o = np.tile([[0.0, 0.0, 3.0]], (5, 1))
    d = np.tile([[0.0, 0.0, -1.0]], (5, 1))
    near = m.trace(o, d).t[0]
    assert 1.9 < near < 2.1
    assert not m.trace(o, d, t_max=near * 0.99).hit.any()
    far = m.trace(o, d, t_min=near + 0.5)
    assert far.hit.all() and 3.9 < far.t[0] < 4.1


def test_counters_and_memory():
    """Counters are per ray; memory is the base mesh, bounds and BVH: independent of N."""
    scene = db.scene("icosphere")
    o, d = sphere_rays(500, 3)
    mems = []
    for N in (1, 64, 1024):
        m = db.method("direct", N=N, threads=1)
        m.prepare(scene)
        h = m.trace(o, d)
        assert h.counters["cells"].shape == (500,) and h.counters["shells"].shape == (500,)
        assert (h.counters["cells"][h.hit] >= 1).all()
        mems.append(m.memory_bytes())
    assert mems[0] == mems[1] == mems[2]
    assert mems[0] < 64 * 1024


@pytest.mark.parametrize("offset", [1e3, 1e5])
@pytest.mark.parametrize("N", [3, 16])
def test_far_scene_and_far_rays_match_brute_force(offset, N, rng_seed):
    """An icosphere moved `offset` away from the origin, shot from 100x farther still: the
    face tests before the walk (slabs padded against the rounding of u . o, shell_scene.hpp)
    and the walk's side tests keep every hit of brute force, at the same face and t."""
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=1)
    v = np.asarray(mesh.vertices)
    c = np.array([offset, -0.5 * offset, 0.25 * offset])
    scene = db.Scene(v + c, mesh.faces, v / np.linalg.norm(v, axis=1, keepdims=True),
                     displacement={"type": "sphere", "radius": 1.05, "center": c.tolist()})
    rng = np.random.default_rng(rng_seed + N)
    n = 1500
    target = c + rng.normal(size=(n, 3)) * 0.7
    o = c + rng.normal(size=(n, 3)) * 100 * offset
    d = target - o
    _direct_matches_brute_force(scene, N, o, d, min_hit_fraction=0.3)


@pytest.mark.parametrize("method", ["direct", "hier", "hierstore"])
@pytest.mark.parametrize("scale", [1e-4, 1.0, 1e2])
@pytest.mark.parametrize("subdivisions, N", [(0, 3), (1, 4), (1, 7)])
def test_rays_through_every_grid_point_hit_it(method, scale, subdivisions, N, rng_seed):
    """A ray from outside aimed exactly at each level-N grid point (vertices, edge and interior
    points) of a scaled icosphere hits it at t = 1. The line meets that point's ruling, where
    the side test cannot order the columns of its fan: direct used to miss about 10 % of these
    and report the far side (tests/test_cache_method.py::test_direct_on_rays_through_grid_points
    has the 80-face case)."""
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(mesh.vertices) * scale
    scene = db.Scene(v, mesh.faces, v / np.linalg.norm(v, axis=1, keepdims=True),
                     displacement={"type": "constant", "value": 0.03 * scale})
    tris, _, _ = micro_mesh(scene, N)
    pts = np.unique(tris.reshape(-1, 3), axis=0)
    rng = np.random.default_rng(rng_seed + N)
    o = pts * 3.0 + rng.normal(size=pts.shape) * 0.2 * scale
    d = pts - o
    t_ref, _ = brute_force(tris, o, d)
    np.testing.assert_allclose(t_ref, 1.0, atol=1e-9)  # each aimed point is the first hit
    m = db.method(method, N=N, threads=1)
    m.prepare(scene)
    h = m.trace(o, d)
    assert h.stats.get("overruns", 0) == 0
    bad = np.flatnonzero(~(np.abs(h.t - 1.0) <= 1e-9))
    assert bad.size == 0, f"{bad.size} of {len(o)} rays: t = {h.t[bad[:5]]}"
