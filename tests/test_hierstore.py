"""`hierstore`: hier's traversal over the level-N heights stored at build. Its answers are
promised bitwise equal to hier's (which tests/test_hier.py holds to brute force), and checked
here against that brute-force oracle too, on twisted normals, snapped per-face edges, every
displacement type and the wide-leaf descent path."""

from __future__ import annotations

import numpy as np
import pytest
from test_hier import (
    DISPLACED,
    SCENES,
    _grazing_rays,
    _vertex_rays,
    assert_matches_brute,
    micro_surface,
)

import dispbench as db
from dispbench.methods import memory
from dispbench.methods.hierstore.method import HierStoreMemoryError, check_memory, height_bytes

from conftest import inside_rays, sphere_rays

FIELDS = ("t", "prim", "bary", "normal")


def _pair(scene: db.Scene, N, **kw) -> tuple[db.Method, db.Method]:
    out = []
    for name in ("hier", "hierstore"):
        m = db.method(name, N=N, threads=2, **kw)
        m.prepare(scene)
        out.append(m)
    return out[0], out[1]


def assert_bitwise(a: db.Hits, b: db.Hits) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.counters.keys() == b.counters.keys()
    for k in a.counters:
        np.testing.assert_array_equal(a.counters[k], b.counters[k], err_msg=k)
    assert b.stats["overruns"] == 0


def _levels(scene: db.Scene, spec, seed: int) -> np.ndarray:
    if spec == "per-face":
        return np.random.default_rng(seed).integers(1, 14, scene.num_faces).astype(np.int32)
    return np.full(scene.num_faces, spec, np.int32)


ALL_SCENES = {**SCENES, **DISPLACED, "pottery": lambda: db.scene("pottery")}


@pytest.mark.parametrize("scene_name", list(ALL_SCENES))
# N = 5 and per-face levels in the default run, N = 1 and 16 too in CI's slow run (the
# default run's time budget: 24 scene x level cases of three builds each).
@pytest.mark.parametrize("N", [pytest.param(1, marks=pytest.mark.slow), 5,
                               pytest.param(16, marks=pytest.mark.slow), "per-face"])
def test_bitwise_equal_to_hier(scene_name, N, rng_seed):
    """Random, grazing and vertex-aimed rays, default leaves and the descent path of wide
    leaves (small budget): t, prim, barycentrics, normals and every counter identical."""
    scene = ALL_SCENES[scene_name]()
    levels = _levels(scene, N, rng_seed)
    c = scene.vertices.mean(axis=0)
    R = float(np.linalg.norm(scene.vertices - c, axis=1).max())
    o1, d1 = sphere_rays(600, rng_seed + 3, radius=2.5 * R, spread=0.5 * R)
    o2, d2 = _grazing_rays(scene, 200, rng_seed + 5)
    o, d = np.concatenate([o1 + c, o2]), np.concatenate([d1, d2])
    if int((levels.astype(np.int64) ** 2).sum()) < 200_000:
        tris, _ = micro_surface(scene, levels, analytic=False)
        o3, d3 = _vertex_rays(tris, 200, rng_seed + 7, None if scene_name != "wavy-sheet"
                              else (-0.95, 0.95))
        o, d = np.concatenate([o, o3]), np.concatenate([d, d3])
    for kw in ({}, {"leaf": 1, "budget": 1.0}, {"budget": 0.0005}):
        a, b = _pair(scene, levels, **kw)
        ha, hb = a.trace(o, d), b.trace(o, d)
        assert ha.hit.any()
        assert_bitwise(ha, hb)


@pytest.mark.parametrize("scene_name, per_face", [
    ("tilted-icosphere", False), ("tilted-icosphere", True), ("bumpy", False),
    ("turbulence", False)])
def test_equals_brute_force(scene_name, per_face, rng_seed):
    """Against the independent oracle directly. Per-face levels (snapped edges) on the analytic
    scene only: the oracle's numpy heights of a snapped point need the analytic formula
    (tests/test_hier.py::micro_surface evaluates other types at the fine barycentrics)."""
    scene = ALL_SCENES[scene_name]()
    levels = (np.random.default_rng(rng_seed).integers(1, 7, scene.num_faces) if per_face
              else np.full(scene.num_faces, 5))
    tris, face_of = micro_surface(scene, levels, analytic=scene_name in SCENES)
    c = scene.vertices.mean(axis=0)
    R = float(np.linalg.norm(scene.vertices - c, axis=1).max())
    o1, d1 = sphere_rays(400, rng_seed, radius=2.5 * R, spread=0.5 * R)
    o2, d2 = _vertex_rays(tris, 200, rng_seed + 1)
    o, d = np.concatenate([o1 + c, o2]), np.concatenate([d1, d2])
    m = db.method("hierstore", N=levels.astype(np.int32), leaf=2, budget=1.0, threads=2)
    m.prepare(scene)
    assert_matches_brute(m.trace(o, d), tris, face_of, o, d, min_hits=0.1)


def test_watertight_from_inside(rng_seed):
    """10^5 rays from inside the closed displaced icosphere never leak (N = 100)."""
    scene = db.scene("icosphere")
    o, d = inside_rays(100_000, rng_seed)
    m = db.method("hierstore", N=100, threads=2)
    m.prepare(scene)
    h = m.trace(o, d)
    assert h.stats["overruns"] == 0 and h.hit.all(), f"{(~h.hit).sum()} rays leaked"


@pytest.mark.parametrize("N", [1, 7, pytest.param(64, marks=pytest.mark.slow), "per-face"])
def test_height_bytes_accounted(N, rng_seed):
    """The stored grid is what height_bytes predicts, on top of exactly hier's memory."""
    scene = db.scene("pottery")
    levels = _levels(scene, N, rng_seed)
    a, b = _pair(scene, levels)
    assert b.height_bytes() == height_bytes(levels)
    assert a.node_bytes() == b.node_bytes()
    assert b.memory_bytes() == a.memory_bytes() + b.height_bytes()
    n = levels.astype(np.int64)
    assert b.height_bytes() >= 8 * int(np.sum((n + 1) * (n + 2) // 2))


def test_memory_guard_refuses_before_building(monkeypatch):
    levels = np.full(20, 4096, np.int32)
    need = height_bytes(levels)
    assert check_memory(levels, available=need) == need
    with pytest.raises(HierStoreMemoryError, match="hierstore's stored level-N grid needs"):
        check_memory(levels, available=need - 1)
    monkeypatch.setattr(memory, "available_bytes", lambda: 1000)
    m = db.method("hierstore", N=64, threads=1)
    with pytest.raises(MemoryError, match="only 0.00 GiB"):
        m.prepare(db.scene("icosphere"))
    assert m.memory_bytes() == 0


@pytest.mark.parametrize("kw, match", [
    ({"leaf": 0}, "leaf"), ({"budget": 0.0}, "budget"), ({"budget": "x"}, "budget"),
    ({"threads": -1}, "threads"), ({"N": 0}, "N"),
])
def test_bad_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        db.method("hierstore", **{"N": 4, **kw})
