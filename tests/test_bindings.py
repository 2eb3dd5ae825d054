"""The C++ bindings: one SceneData per Scene, bound in the data floor's extension and shared by
reference by every tracer of every method extension; levels per tracer; no upward include."""

from __future__ import annotations

import gc
import re
import weakref
from pathlib import Path

import numpy as np
import pytest

import dispbench as db
from dispbench.datasets import _displacement
from dispbench.datasets._displacement import SceneData
from dispbench.methods.base import core_tracer_args
from dispbench.methods.cache._cache import CacheTracer
from dispbench.methods.direct._direct import DirectTracer
from dispbench.methods.hier._hier import HierTracer
from dispbench.methods.march._march import MarchTracer
from dispbench.methods.pretess import _pretess

ROOT = Path(__file__).resolve().parent.parent

ICO = db.scene("icosphere", subdivisions=1)
F = ICO.num_faces

# One constructor per C++ tracer type, from (scene, N): each lives in its own extension.
TRACERS = {
    "direct": lambda s, N: DirectTracer(scene=s, N=N),
    "march": lambda s, N: MarchTracer(scene=s, N=N, step=0.0, refine=8, jitter=False, seed=0),
    "hier": lambda s, N: HierTracer(scene=s, N=N, leaf=2, max_bytes_per_tri=20.0, threads=1),
    "cache": lambda s, N: CacheTracer(scene=s, N=N, threads=1, slots_per_thread=F),
}


def _rays(n: int = 500, seed: int = 0) -> tuple[np.ndarray, ...]:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return np.zeros((n, 3)), d, np.zeros(n), np.full(n, np.inf)


def _levels(N: int) -> np.ndarray:
    return np.full(F, N, np.int32)


def _fresh_core(scene: db.Scene) -> SceneData:
    """A second SceneData with the same arrays (not the scene's own)."""
    return SceneData(**scene.core_arrays(), h_lo=scene.h_lo, h_hi=scene.h_hi)


@pytest.mark.parametrize("name", sorted(TRACERS))
def test_every_method_extension_accepts_the_data_floors_scene_type(name):
    # SceneData is bound in dispbench.datasets._displacement only; each tracer is bound in its
    # own NB_STATIC extension, and nanobind shares the type between them.
    tracer = TRACERS[name](ICO.core, _levels(3))
    assert tracer.scene is ICO.core  # the very object: no copy of the scene
    r = tracer.trace(*_rays(), 1)
    assert (r["prim"] >= 0).all()  # rays from the centre of a closed sphere all hit
    with pytest.raises(TypeError):
        TRACERS[name](ICO.core_arrays(), _levels(3))


def test_pretess_functions_accept_the_scene_type():
    tess = _pretess.tessellate(ICO.core, N=_levels(2), threads=1)
    assert len(tess["indices"]) == 4 * F
    core = _pretess.Core(ICO.core, N=_levels(2), keep_points=True, threads=1)
    assert core.scene is ICO.core


def test_core_tracer_args_pass_the_shared_scene():
    args = core_tracer_args(ICO, _levels(4))
    assert set(args) == {"scene", "N"} and args["scene"] is ICO.core
    m = db.method("direct", N=4, threads=1)
    m.prepare(ICO)
    assert m._tracer.scene is ICO.core


def test_the_tracer_keeps_its_scene_alive():
    core = _fresh_core(ICO)
    ref = weakref.ref(core)
    tracer = DirectTracer(scene=core, N=_levels(5))
    expect = DirectTracer(scene=ICO.core, N=_levels(5)).trace(*_rays(), 1)
    del core
    gc.collect()
    assert ref() is not None  # held by the tracer (keep_alive), not freed under it
    got = tracer.trace(*_rays(), 1)
    for k in ("t", "prim", "bary", "normal"):
        np.testing.assert_array_equal(got[k], expect[k])
    del tracer
    gc.collect()
    assert ref() is None  # and released with it


@pytest.mark.parametrize("name", sorted(TRACERS))
def test_levels_belong_to_the_tracer_not_the_scene(name):
    # Tracers at different levels on one scene: each traces as if it were alone on its scene.
    rng = np.random.default_rng(3)
    per_face = rng.integers(1, 7, F).astype(np.int32)
    a = TRACERS[name](ICO.core, per_face)
    b = TRACERS[name](ICO.core, _levels(60))
    alone = TRACERS[name](_fresh_core(ICO), per_face)
    rays = _rays(800, seed=4)
    ra, rb, r_alone = a.trace(*rays, 1), b.trace(*rays, 1), alone.trace(*rays, 1)
    for k in ("t", "prim", "bary", "normal"):
        np.testing.assert_array_equal(ra[k], r_alone[k])
    # The levels did differ (march's limit surface of the sphere does not depend on N; its
    # steps do, once a cell is thinner than the shell).
    assert any(not np.array_equal(ra[k], rb[k]) for k in ra if not np.isscalar(ra[k]))


def test_memory_counts_the_shared_scene_and_the_tracers_levels():
    core = ICO.core
    for name, make in TRACERS.items():
        t = make(core, _levels(4))
        # N (F,) and edge_N (F,3) int32 are the tracer's own; the scene is counted in full.
        assert t.memory_bytes() > core.memory_bytes() + 16 * F, name
    # direct holds nothing per level: equal bytes at N = 2 and N = 200.
    assert (TRACERS["direct"](core, _levels(2)).memory_bytes()
            == TRACERS["direct"](core, _levels(200)).memory_bytes())


def test_scene_data_checks_and_bounds_are_set_once():
    with pytest.raises(ValueError, match="already set"):
        ICO.core.set_bounds(ICO.h_lo, ICO.h_hi)
    bare = SceneData(**ICO.core_arrays())
    assert not bare.has_bounds and bare.num_faces == F
    with pytest.raises(ValueError, match="h_lo and h_hi need one entry per face"):
        DirectTracer(scene=bare, N=_levels(2))
    with pytest.raises(ValueError, match="h_lo and h_hi need one entry per face"):
        bare.set_bounds(ICO.h_lo[:3], ICO.h_hi[:3])
    assert not bare.has_bounds  # a refused set leaves none
    bare.set_bounds(ICO.h_lo, ICO.h_hi)
    r = DirectTracer(scene=bare, N=_levels(2)).trace(*_rays(), 1)
    np.testing.assert_array_equal(
        r["t"], DirectTracer(scene=ICO.core, N=_levels(2)).trace(*_rays(), 1)["t"])
    with pytest.raises(ValueError, match=r"scene: N\[2\] = 0 is outside"):
        DirectTracer(scene=ICO.core, N=np.array([4, 4, 0] + [4] * (F - 3), np.int32))


def test_evaluators_read_the_scene_object():
    lo, hi = _displacement.face_bounds(ICO.core, threads=1)
    assert lo.shape == hi.shape == (F,)
    h = _displacement.eval_heights(ICO.core, face_ids=np.zeros(1, np.int32),
                                   bary=np.full((1, 3), 1 / 3))
    np.testing.assert_array_equal(h, ICO.heights(np.zeros(1, np.int32), np.full((1, 3), 1 / 3)))


# -- layout: what the data floor's C++ may include -----------------------------------------------
DATA_DIRS = [ROOT / "datasets" / "core" / "include", ROOT / "datasets" / "core" / "src"]


@pytest.mark.skipif(not (ROOT / "datasets" / "core").is_dir(),
                    reason="the C++ sources are not beside the tests (installed package)")
def test_no_include_runs_upward():
    # Every quoted include of the data floor's C++ resolves inside datasets/core, searched as
    # the compiler does for _displacement (the file's own folder, then its include dirs).
    files = [p for p in (ROOT / "datasets").rglob("*") if p.suffix in (".cpp", ".hpp")]
    assert files
    for p in files:
        for inc in re.findall(r'^\s*#\s*include\s+"([^"]+)"', p.read_text(), re.M):
            hits = [d / inc for d in [p.parent, *DATA_DIRS] if (d / inc).is_file()]
            assert hits, f"{p.relative_to(ROOT)}: #include \"{inc}\" is not in datasets/core"
            where = hits[0].resolve()
            assert (ROOT / "datasets" / "core") in where.parents, \
                f"{p.relative_to(ROOT)}: #include \"{inc}\" resolves to {where}"
    # And the build gives the data floor's extension the data floor's directories alone.
    cmake = (ROOT / "CMakeLists.txt").read_text()
    assert re.search(r"dispbench_module\(_displacement \S+ DATA ", cmake)
