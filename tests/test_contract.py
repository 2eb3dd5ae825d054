"""The Method contract, parametrized over the registry: every registered method, built-in
or plugged in (tests/conftest.py adds ``vertexflat`` through an entry point), is checked
with no edits here."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db
from dispbench.methods import registry

from conftest import sphere_rays

METHODS = registry.names()


def _make(name: str, threads: int):
    cls = registry.get(name)
    params = {"threads": threads}
    if "N" in cls.params and name != "vertexflat":
        params["N"] = 4
    return db.method(name, **params)


@pytest.fixture(scope="module")
def scene():
    return db.scene("icosphere")


@pytest.fixture(scope="module")
def rays():
    o, d = sphere_rays(600, 11)
    return db.Rays.make(o, d)


def test_the_example_plugin_is_discovered():
    assert "vertexflat" in METHODS
    assert {"direct"} <= set(METHODS)


@pytest.mark.parametrize("name", METHODS)
def test_class_attributes(name):
    cls = registry.get(name)
    assert cls.name == name
    assert isinstance(cls.knob, str) and cls.knob
    assert isinstance(cls.description, str) and cls.description
    assert "threads" in cls.params


@pytest.mark.parametrize("name", METHODS)
def test_shapes_dtypes_and_miss_encoding(name, scene, rays):
    m = _make(name, 1)
    stats = m.prepare(scene)
    assert isinstance(stats, db.BuildStats) and stats.build_s >= 0
    h = m.trace(rays)
    n = len(rays)
    assert h.t.shape == (n,) and h.t.dtype == np.float64
    assert h.prim.shape == (n,) and h.prim.dtype == np.int32
    assert h.bary.shape == (n, 2) and h.bary.dtype == np.float64
    assert h.normal.shape == (n, 3) and h.normal.dtype == np.float64
    miss = h.prim < 0
    assert 0 < miss.sum() < n, "the ray set should hold both hits and misses"
    assert np.all(np.isinf(h.t[miss])) and np.all(h.prim[miss] == -1)
    assert np.all(np.isfinite(h.t[~miss]))
    assert np.all((h.prim[~miss] >= 0) & (h.prim[~miss] < scene.num_faces))
    assert np.all(h.t[~miss] >= rays.t_min[~miss])
    np.testing.assert_allclose(np.linalg.norm(h.normal[~miss], axis=1), 1.0, atol=1e-5)
    b = h.bary[~miss]
    assert np.all(b >= -1e-6) and np.all(b.sum(axis=1) <= 1 + 1e-6)
    for key, c in h.counters.items():
        assert c.shape == (n,), key
    assert isinstance(m.memory_bytes(), int) and m.memory_bytes() > 0


@pytest.mark.parametrize("name", METHODS)
def test_deterministic_and_thread_independent(name, scene, rays):
    results = []
    for threads in (1, 2, 2):
        m = _make(name, threads)
        m.prepare(scene)
        results.append(m.trace(rays))
    for other in results[1:]:
        np.testing.assert_array_equal(results[0].prim, other.prim)
        np.testing.assert_array_equal(results[0].t, other.t)
        np.testing.assert_array_equal(results[0].bary, other.bary)
        np.testing.assert_array_equal(results[0].normal, other.normal)


@pytest.mark.parametrize("name", METHODS)
def test_t_max_is_respected(name, scene, rays):
    m = _make(name, 1)
    m.prepare(scene)
    full = m.trace(rays)
    hit = full.hit
    cut = m.trace(rays.origins, rays.directions, t_max=np.where(hit, 0.5 * full.t, np.inf))
    assert not cut.hit[hit].any()


@pytest.mark.parametrize("name", METHODS)
def test_errors(name, scene):
    m = _make(name, 1)
    with pytest.raises(RuntimeError):
        m.trace(np.zeros((1, 3)), np.ones((1, 3)))
    with pytest.raises(ValueError, match="unknown parameter"):
        db.method(name, not_a_parameter=1)
