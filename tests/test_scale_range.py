"""The documented numeric range, 1e-100 to 1e100: every tracer (pretess aside: its float32
frame is tested in test_pretess.py) traces a scene scaled anywhere in it like the unit scene,
against an independent oracle at the same scale (brute force over the level-N micro-surface,
numpy, whose products of up to three coordinates stay in double's range there).

Before the internal frame (methods/core/include/dispbench/frame.hpp) every method missed every
ray from a scale of 1e42 (float BVH boxes at infinity, eighth powers of coordinates past
1e308), march missed from 1e-78 and scenes below 1e-85 were refused as degenerate."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db

from brute import brute_force, micro_mesh

SCALES = [1e-100, 1e-90, 1e-42, 1.0, 1e42, 1e90, 1e100]
EXACT = ["direct", "hier", "hierstore", "cache"]
N = 8
# The unit scene is a sphere of radius 0.5 (its shell reaches 0.63, its extent is 1.47, above
# the smallest accepted 1e-100 at s = 1e-100) and the rays start on radius 0.9, so that at
# 1e100 every coordinate (vertices, shell corners, origins) stays within MAX_COORD = 1e100.
UNIT = 0.5


def _params(name: str) -> dict:
    return {"cache": {"budget_mb": 4.0}, "hier": {"leaf": 2}}.get(name, {})


def scene_at(s: float) -> db.Scene:
    """The sphere-displaced icosahedron of radius UNIT * s."""
    ico = db.scene("icosphere")
    r = UNIT * s
    return db.Scene(ico.vertices * r, ico.faces, ico.normals,
                    displacement={"type": "sphere", "radius": r}, name=f"ico-x{s:g}")


def unit_rays(n: int = 60, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Rays from radius 0.9 toward points within 0.3 of the centre (most hit), and the
    reproducer of issue 21: from (0.9, 0.005, 0) along -x."""
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o = 0.9 * o / np.linalg.norm(o, axis=1, keepdims=True)
    target = 0.3 * rng.uniform(-1, 1, size=(n, 3))
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.vstack([o, [[0.9, 0.01 * UNIT, 0.0]]])
    d = np.vstack([d, [[-1.0, 0.0, 0.0]]])
    return o, d


def _trace(name: str, scene: db.Scene, o: np.ndarray, d: np.ndarray) -> db.Hits:
    m = db.method(name, N=N, threads=1, **_params(name))
    m.prepare(scene)
    return m.trace(o, d)


@pytest.mark.parametrize("s", SCALES, ids=lambda s: f"{s:g}")
@pytest.mark.parametrize("name", EXACT)
def test_exact_methods_match_brute_force_at_scale(name, s):
    scene = scene_at(s)
    o, d = unit_rays()
    o = o * s
    tris, face_of, _ = micro_mesh(scene, N)
    t_ref, tri = brute_force(tris, o, d)
    h = _trace(name, scene, o, d)
    hit_ref = np.isfinite(t_ref)
    assert hit_ref.sum() > 40 and hit_ref[-1], "the rays must mostly hit"
    np.testing.assert_array_equal(h.hit, hit_ref)
    np.testing.assert_array_equal(h.prim[hit_ref], face_of[tri[hit_ref]])
    np.testing.assert_allclose(h.t[hit_ref] / s, t_ref[hit_ref] / s, rtol=1e-9, atol=0)
    # The ray: it meets the displaced sphere of radius UNIT s near x = UNIT s (within
    # the level-8 faceting), i.e. at t = (0.9 - UNIT) s.
    assert abs(h.t[-1] / s - (0.9 - UNIT)) < 2e-3
    assert np.all(np.abs(np.linalg.norm(h.normal[hit_ref], axis=1) - 1) < 1e-12)


@pytest.mark.parametrize("s", SCALES, ids=lambda s: f"{s:g}")
def test_march_at_scale_matches_unit_scale(s):
    """march intersects the continuous surface, not the micro-mesh: its hits at scale s are
    its hits at scale 1, scaled (to rounding), and within a cell's faceting of brute force."""
    o, d = unit_rays()
    ref = _trace("march", scene_at(1.0), o, d)
    h = _trace("march", scene_at(s), o * s, d)
    assert ref.hit.sum() > 40
    np.testing.assert_array_equal(h.hit, ref.hit)
    np.testing.assert_array_equal(h.prim[h.hit], ref.prim[ref.hit])
    np.testing.assert_allclose(h.t[h.hit] / s, ref.t[ref.hit], rtol=1e-7, atol=0)
    assert abs(h.t[-1] / s - (0.9 - UNIT)) < 2e-3


@pytest.mark.parametrize("name", EXACT + ["march"])
def test_power_of_two_scales_give_the_same_bits(name):
    """Outside [2^-40, 2^40] a scene is traced in the frame that brings it to unit size, so
    the same scene at 2^-300, 2^-150, 2^150 and 2^300 gives bitwise the same hits, t scaled
    by the power of two exactly."""
    o, d = unit_rays()
    runs = {k: _trace(name, scene_at(2.0**k), o * 2.0**k, d) for k in (-300, -150, 150, 300)}
    ref = runs[150]
    for k, h in runs.items():
        np.testing.assert_array_equal(h.prim, ref.prim)
        np.testing.assert_array_equal(h.t * 2.0 ** (150 - k), ref.t)
        np.testing.assert_array_equal(h.bary, ref.bary)
        np.testing.assert_array_equal(h.normal, ref.normal)


@pytest.mark.parametrize("s", [1e-100, 1e-90], ids=lambda s: f"{s:g}")
def test_tiny_scenes_are_not_degenerate(s):
    """The degenerate-face test is the face's shape (its area against its longest edge),
    not its area in absolute terms: at 1e-90 that underflowed to zero."""
    scene = scene_at(s)
    assert scene.num_faces == 20 and np.all(scene.h_hi > scene.h_lo)


def test_below_the_range_is_refused():
    ico = db.scene("icosphere")
    with pytest.raises(ValueError, match=r"vertices: the mesh's extent .* is 2\.94674e-101, below"):
        db.Scene(ico.vertices * 1e-101, ico.faces, ico.normals)


@pytest.mark.parametrize("s", [1e-100, 1.0, 1e100], ids=lambda s: f"{s:g}")
def test_a_sliver_is_degenerate_at_every_scale(s):
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 1e-15, 0.0]]) * s
    n = np.tile([0.0, 0.0, 1.0], (3, 1))
    with pytest.raises(ValueError, match=r"faces: face 0 is degenerate"):
        db.Scene(v, [[0, 1, 2]], n)
    # Small against the mesh but well shaped: a face's size alone is not degeneracy (the
    # old test, area against the mesh's size squared, refused this one).
    v2 = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                   [2.0, 0.0, 0.0], [2.0 + 1e-9, 0.0, 0.0], [2.0, 1e-9, 0.0]])
    v2 *= 0.4 * s if s > 1 else s
    db.Scene(v2, [[0, 1, 2], [3, 4, 5]], np.tile([0.0, 0.0, 1.0], (6, 1)))


@pytest.mark.parametrize("name", EXACT + ["march"])
def test_origin_beyond_the_frame_is_refused(name):
    """A scene of size 1e-90 is traced scaled up by about 2^299; an origin more than 1e100
    times its size away would leave the kernels' range there, and is refused by name (first by
    methods/base.py's check_ray_reach: a ray meeting the scene from beyond 2^34 scene radii;
    the binding's own check of the framed coordinates is behind it)."""
    scene = scene_at(1e-90)
    m = db.method(name, N=4, threads=1, **_params(name))
    m.prepare(scene)
    o = np.array([[0.9e-90, 0.0, 0.0], [1e20, 0.0, 0.0]])
    d = np.array([[-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"origins\[1\]: .*beyond 2\^34"):
        m.trace(o, d)
    assert m.trace(o[:1], d[:1]).hit[0]


@pytest.mark.parametrize("name", ["direct", "hier", "hierstore", "cache", "march"])
def test_rays_from_beyond_double_resolution_are_refused(name):
    """A unit scene and rays from 1e15 to 1e30 away along -x: a double t there cannot resolve
    the hit to 2^-18 of the scene (at 1e20 every method was off by 1.6e4 and cache missed), so
    the ray is refused by name; one from 1e10 still hits at the right t, and a far ray that
    points away from the scene is traced (a miss)."""
    sc = db.scene("icosphere")
    m = db.method(name, N=8, threads=1, **_params(name))
    m.prepare(sc)
    dirs = np.array([[-1.0, 0.0, 0.0]])
    for far in (1e15, 1e20, 1e30):
        with pytest.raises(ValueError, match=r"origins\[0\]: .*beyond 2\^34"):
            m.trace(np.array([[far, 0.01, 0.02]]), dirs)
    near = m.trace(np.array([[1e10, 0.01, 0.02]]), dirs)
    assert near.hit[0] and abs(near.t[0] - 1e10 + 1.0) < 0.01
    assert not m.trace(np.array([[1e20, 0.01, 0.02]]), -dirs).hit[0]
