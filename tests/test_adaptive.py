"""Per-face detail levels: edges between faces of different N are made conforming, so the
displaced surface stays closed."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db

from conftest import assert_clean_walk


def _levels(scene: db.Scene, seed: int, lo: int, hi: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(lo, hi + 1, scene.num_faces).astype(np.int32)


@pytest.mark.parametrize("lo, hi", [(1, 6), (3, 40)])
def test_adaptive_levels_do_not_leak(lo, hi, rng_seed):
    """10^5 rays from inside the closed icosphere (80 faces, random per-face N) all hit."""
    scene = db.scene("icosphere", subdivisions=1)
    N = _levels(scene, rng_seed, lo, hi)
    rng = np.random.default_rng(rng_seed)
    n = 100_000
    o = rng.uniform(-0.4, 0.4, size=(n, 3))
    d = rng.normal(size=(n, 3))
    m = db.method("direct", N=N, threads=2)
    m.prepare(scene)
    h = m.trace(o, d)
    assert_clean_walk(h)
    assert h.hit.all(), f"{(~h.hit).sum()} rays leaked"


def test_uniform_array_equals_scalar_level(rng_seed):
    """An (F,) array holding one value is the same surface as the scalar level."""
    scene = db.scene("icosphere", subdivisions=1)
    rng = np.random.default_rng(rng_seed)
    o = rng.uniform(-0.4, 0.4, size=(5000, 3))
    d = rng.normal(size=(5000, 3))
    a = db.method("direct", N=7, threads=2)
    b = db.method("direct", N=np.full(scene.num_faces, 7), threads=2)
    a.prepare(scene)
    b.prepare(scene)
    ha, hb = a.trace(o, d), b.trace(o, d)
    np.testing.assert_array_equal(ha.t, hb.t)
    np.testing.assert_array_equal(ha.prim, hb.prim)


def test_per_face_level_shape_is_checked():
    scene = db.scene("icosphere")
    m = db.method("direct", N=np.full(7, 4))
    with pytest.raises(ValueError, match=r"N: per-face levels need shape \(20,\)"):
        m.prepare(scene)
    with pytest.raises(ValueError, match=r"N\[2\] = 0 is below the smallest level 1"):
        db.method("direct", N=[3, 3, 0, 3])


def test_named_per_face_level_is_the_scenes_array(rng_seed):
    """N="per-face" (a suite's knob value, passed to the method as is) traces the scene's
    meta["N_per_face"]: the same hits as that array given directly; the method's config names
    the level "per-face" both ways, and a scene without the meta is refused by name."""
    scene = db.scene("icosphere", subdivisions=1)
    levels = _levels(scene, rng_seed, 1, 9)
    scene.meta["N_per_face"] = levels
    rng = np.random.default_rng(rng_seed)
    o = rng.uniform(-0.4, 0.4, size=(3000, 3))
    d = rng.normal(size=(3000, 3))
    named, given = db.method("direct", N="per-face", threads=2), db.method("direct", N=levels)
    named.prepare(scene)
    given.prepare(scene)
    hn, hg = named.trace(o, d), given.trace(o, d)
    np.testing.assert_array_equal(hn.t, hg.t)
    np.testing.assert_array_equal(hn.prim, hg.prim)
    assert named.config()["N"] == given.config()["N"] == "per-face"
    with pytest.raises(ValueError, match=r"N=per-face: scene 'icosphere.*' has no meta"):
        db.method("direct", N="per-face").prepare(db.scene("icosphere"))
    bad = db.scene("icosphere")
    bad.meta["N_per_face"] = np.full(20, 4)
    bad.meta["N_per_face"][3] = 0
    with pytest.raises(ValueError, match=r"N \(meta\['N_per_face'\]\)\[3\] = 0 is below"):
        db.method("direct", N="per-face").prepare(bad)
