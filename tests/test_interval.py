"""The interval contract and the secondary-ray rule, for every registered method.

Contract (docs/methods.md, "The interval contract"): a hit is reported only if its t lies in the
CLOSED interval [t_min, t_max], compared bitwise; so t_max = t* (a hit's own distance)
returns that hit with the same t, and t_max just below t* does not. Secondary rays follow the
one rule of ``dispbench.datasets.secondary`` and never re-hit the micro-triangle they leave
(pbrt's re-hit test).
"""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db
from dispbench.datasets.secondary import OFFSET_REL, offset_extent, spawn
from dispbench.methods import registry

from conftest import sphere_rays
from meshes import wavy_sheet

METHODS = registry.names()


def _make(name: str, N: int = 6):
    params = {"threads": 2}
    if "N" in registry.get(name).params and name != "vertexflat":
        params["N"] = N
    return db.method(name, **params)


@pytest.fixture(scope="module")
def scene():
    return db.scene("icosphere")


@pytest.fixture(scope="module")
def rays():
    o, d = sphere_rays(3000, 21)
    return db.Rays.make(o, d)


@pytest.fixture(scope="module", params=METHODS)
def traced(request, scene, rays):
    m = _make(request.param)
    m.prepare(scene)
    return request.param, m, m.trace(rays)


def test_hits_lie_in_the_interval_bitwise(traced, rays):
    name, m, full = traced
    hit = full.hit
    assert hit.sum() > 1000
    rng = np.random.default_rng(5)
    t = np.where(hit, full.t, 3.0)
    # Bounds a few ulps to 1e-3 either side of the hits, and random ones.
    for lo, hi in [(0.0, 1 - 1e-9), (0.0, 1 - 1e-15), (1 + 1e-15, np.inf), (1e-3, 1 - 1e-3),
                   (None, None)]:
        if lo is None:
            t_min = rng.uniform(0, 1, len(t)) * t
            t_max = t_min + rng.uniform(0, 2, len(t)) * t
        else:
            t_min = lo * t
            t_max = hi * t
        h = m.trace(rays.origins, rays.directions, t_min, t_max)
        ok = h.hit
        assert np.all(h.t[ok] >= t_min[ok]) and np.all(h.t[ok] <= t_max[ok]), (name, lo, hi)


def test_t_max_at_the_hit_returns_it(traced, rays):
    name, m, full = traced
    hit = full.hit
    h = m.trace(rays.origins, rays.directions, None, np.where(hit, full.t, np.inf))
    np.testing.assert_array_equal(h.prim, full.prim)
    np.testing.assert_array_equal(h.t, full.t)


T_MIN_KNOWN = {
    "march": "march re-samples from t_min (its first sample sits on the root, whose sign is "
             "then a coin toss): t_min = t* returns the hit for about half of the rays",
    "embreesubdiv": "Embree's float32 t on its own tessellation (no double triangle to refine "
                    "it on): traced again from t_min = t*, the float32 ray starts elsewhere and "
                    "the same hit comes back a few ulps before t_min (then retraced past it)",
}


def test_t_min_at_the_hit_returns_it(traced, rays, request):
    name, m, full = traced
    if name in T_MIN_KNOWN:
        request.applymarker(pytest.mark.xfail(strict=True, reason=T_MIN_KNOWN[name]))
    hit = full.hit
    h = m.trace(rays.origins, rays.directions, np.where(hit, full.t, 0.0), None)
    np.testing.assert_array_equal(h.prim[hit], full.prim[hit])
    np.testing.assert_array_equal(h.t[hit], full.t[hit])


def _rehits(m, sc: db.Scene, first: db.Hits, rays: db.Rays, per_point: int, seed: int):
    """Rays leaving each hit in uniform directions over both hemispheres, by the rule; the
    number that hit again within 1e-4 of the scene size, and the number traced."""
    hit = first.hit
    p = first.points(rays)[hit]
    n = first.normal[hit]
    p, n = np.repeat(p, per_point, axis=0), np.repeat(n, per_point, axis=0)
    prim = np.repeat(first.prim[hit], per_point)
    rng = np.random.default_rng(seed)
    d = rng.normal(size=p.shape)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # A tenth of them grazing: within 1e-3 rad of the tangent plane.
    g = rng.random(len(d)) < 0.1
    d[g] -= np.einsum("ij,ij->i", d[g], n[g])[:, None] * n[g]
    d[g] += rng.uniform(-1e-3, 1e-3, (g.sum(), 1)) * n[g]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o, t0 = spawn(p, n, d, offset_extent(sc))
    h = m.trace(o, d, t0, None)
    again = h.hit & (h.prim == prim) & (h.t < 1e-4 * sc.size)
    return int(again.sum()), len(d)


@pytest.mark.parametrize("scene_name", ["icosphere", "wavy-sheet"])
def test_secondary_rays_never_rehit_their_start(scene_name, rays):
    sc = db.scene("icosphere") if scene_name == "icosphere" else wavy_sheet()
    for name in METHODS:
        if registry.unavailable_reason(name):
            continue  # an optional library missing here (its own tests report the skip)
        if name == "embreesubdiv":
            # Embree's tessellation is not the level-N one and folds: its displaced quads are
            # split along a fixed diagonal, so the icosphere's is locally concave and a grazing
            # ray leaving one micro-triangle inward truly hits a neighbour (measured at N = 8:
            # 1 ray of 3,996 at t = 2.5e-4, normals 6 degrees apart); the test cannot tell that
            # from a re-hit, having no micro-triangle id.
            continue
        for N in ([1, 8] if name != "vertexflat" else [1]):
            m = _make(name, N)
            m.prepare(sc)
            first = m.trace(rays)
            again, total = _rehits(m, sc, first, rays, per_point=2, seed=N)
            assert total > 1000
            assert again == 0, (name, N, again, total)


def test_without_the_offset_rays_do_rehit(scene, rays):
    """The test above has teeth: from the bare hit point with t_min = 0, rays re-hit."""
    m = _make("direct", 8)
    m.prepare(scene)
    first = m.trace(rays)
    hit = first.hit
    p, n = first.points(rays)[hit], first.normal[hit]
    d = np.random.default_rng(1).normal(size=p.shape)
    d *= np.sign(np.einsum("ij,ij->i", d, n))[:, None]  # away from the surface
    h = m.trace(p, d)
    assert (h.hit & (h.t < 1e-9)).mean() > 0.1


def test_spawn_rule():
    p = np.array([[1.0, 0, 0], [0, 0, 3.0]])
    n = np.array([[2.0, 0, 0], [0, 0, 1.0]])
    d = np.array([[-1.0, 0, 0], [0, 1.0, 1.0]])
    o, t0 = spawn(p, n, d, extent=2.0)
    np.testing.assert_array_equal(t0, 0.0)
    np.testing.assert_allclose(o, [[1 - OFFSET_REL * 2.0, 0, 0], [0, 0, 3 + OFFSET_REL * 3.0]])
    with pytest.raises(ValueError, match="normals: row 0"):
        spawn(p, np.zeros((2, 3)), d, 1.0)
