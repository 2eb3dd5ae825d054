"""A user's h_range (issue 21, item 6): refused only where a sampled height shows it wrong,
otherwise traced as its union with the evaluators' conservative bound (never narrower than
what is proven). The sphere displacement on the icosahedron has the true range [0, 0.25841]
(0 at the vertices, 0.258409 at the face centres); its computed enclosure is wider."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db

from brute import brute_force, micro_mesh

SPHERE = {"type": "sphere", "radius": 1.0}


def _ico(**kw) -> db.Scene:
    ico = db.scene("icosphere")
    return db.Scene(ico.vertices, ico.faces, ico.normals, displacement=SPHERE, **kw)


@pytest.mark.parametrize("rng", [(0.0, 0.25841), (-0.00026, 0.2587)],
                         ids=["exact", "0.1%-wider"])
def test_a_correct_range_is_accepted_and_never_narrows_the_shell(rng):
    computed = _ico()
    s = _ico(h_range=rng)
    # The enclosure [-0.000536, 0.259651] is wider than the true range: it is kept.
    assert np.all(s.h_lo <= computed.h_lo) and np.all(s.h_hi >= computed.h_hi)
    assert np.all(s.h_lo <= rng[0]) and np.all(s.h_hi >= rng[1])
    rays = db.rays("random", s, count=400, seed=5)
    a = db.method("direct", N=8, threads=1)
    a.prepare(s)
    b = db.method("direct", N=8, threads=1)
    b.prepare(computed)
    ha, hb = a.trace(rays), b.trace(rays)
    np.testing.assert_array_equal(ha.prim, hb.prim)
    np.testing.assert_array_equal(ha.t, hb.t)


def test_hits_with_a_wide_range_match_brute_force():
    s = _ico(h_range=(-0.5, 0.75))
    assert np.all(s.h_lo <= -0.5) and np.all(s.h_hi >= 0.75)
    rays = db.rays("random", s, count=200, seed=9)
    tris, face_of, _ = micro_mesh(s, 6)
    t_ref, tri = brute_force(tris, rays.origins, rays.directions)
    for name in ("direct", "hier", "march"):
        m = db.method(name, N=6, threads=1)
        m.prepare(s)
        h = m.trace(rays)
        if name == "march":  # the continuous surface: agreement on most rays only
            assert np.mean(h.hit == np.isfinite(t_ref)) > 0.97
            continue
        np.testing.assert_array_equal(h.hit, np.isfinite(t_ref))
        np.testing.assert_allclose(h.t[h.hit], t_ref[h.hit], rtol=1e-9)


@pytest.mark.parametrize("rng, where", [
    ((0.0, 0.2584), r"height 0\.258409 at barycentrics \[0\.333333, 0\.333333, 0\.333333\]"),
    ((0.001, 0.3), r"height [-0-9.e]+ at barycentrics \[[01]\.0, [01]\.0, [01]\.0\]"),
], ids=["centre-above-hi", "vertex-below-lo"])
def test_a_range_a_sample_shows_wrong_is_refused(rng, where):
    with pytest.raises(ValueError, match=rf"h_range: at face 0, .* does not contain the "
                                         rf"displacement's {where}"):
        _ico(h_range=rng)


def test_a_per_face_range_is_checked_per_face():
    hi = np.full(20, 0.3)
    hi[7] = 0.2
    with pytest.raises(ValueError, match=r"h_range: at face 7, \[0, 0\.2\] does not contain"):
        _ico(h_range=(0.0, hi))
    hi[7] = 0.3
    s = _ico(h_range=(np.zeros(20), hi))
    assert np.all(s.h_hi >= 0.3)


def test_a_range_right_at_the_samples_but_wrong_between_them_is_widened():
    """High-frequency noise: its extremes between the level-32 samples lie outside the
    sampled range, which the samples cannot refute; the traced shell is still the union with
    the proven enclosure, so no micro-triangle leaves it."""
    ico = db.scene("icosphere")
    spec = {"type": "noise", "amplitude": 0.05, "frequency": 40.0, "octaves": 1}
    computed = db.Scene(ico.vertices, ico.faces, ico.normals, displacement=spec)
    _, h = computed._range_samples()
    s = db.Scene(ico.vertices, ico.faces, ico.normals, displacement=spec,
                 h_range=(h.min(axis=1), h.max(axis=1)))
    assert np.all(s.h_lo <= computed.h_lo) and np.all(s.h_hi >= computed.h_hi)
    dense = np.random.default_rng(0).dirichlet([1, 1, 1], 4000)
    hd = s.heights(np.repeat(np.arange(20, dtype=np.int32), 4000), np.tile(dense, (20, 1)))
    hd = hd.reshape(20, 4000)
    assert np.all(hd.min(axis=1) >= s.h_lo) and np.all(hd.max(axis=1) <= s.h_hi)
    assert np.any(hd.max(axis=1) > h.max(axis=1)), "the samples should miss some extremes"
