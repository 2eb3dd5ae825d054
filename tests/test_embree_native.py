"""The native Embree 3 methods (embree, embreegrid, embreesubdiv) against pretess and direct:
the same base face and micro-triangle on common hits with t within float error, the same
hits for every packet size, rays from inside the icosphere, the memory monitor and its
guard. Skipped (with the reason) where the system Embree 3 is not installed; the tests of
the unavailable state run everywhere."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db
from dispbench.harness import leaks
from dispbench.methods import registry
from dispbench.methods.embree import native
from dispbench.methods.registry import MethodUnavailableError

from conftest import sphere_rays

NATIVE = ("embree", "embreegrid", "embreesubdiv")
MICRO = ("embree", "embreegrid")  # the ones that trace the level-N micro-surface
needs_embree = pytest.mark.skipif(bool(registry.unavailable_reason("embree")),
                                  reason=registry.unavailable_reason("embree") or "available")


def _micro_cell(bary: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """The level-N cell (lattice square index, upper flag) holding each hit's barycentrics,
    and the hit's distance to the cell's sides in lattice units (small: on a micro-edge)."""
    X, Y = bary[:, 0] * N, bary[:, 1] * N
    p, q = np.floor(X), np.floor(Y)
    fu, fv = X - p, Y - q
    upper = fu + fv > 1
    cell = (p * (N + 1) + q) * 2 + upper
    edge = np.minimum.reduce([fu, fv, 1 - fu, 1 - fv, np.abs(fu + fv - 1)])
    return cell, edge


@pytest.fixture(scope="module")
def scene():
    return db.scene("icosphere")


@pytest.fixture(scope="module")
def rays():
    o, d = sphere_rays(4000, 24)
    return db.Rays.make(o, d)


@needs_embree
@pytest.mark.parametrize("name", MICRO)
@pytest.mark.parametrize("N", [1, 7, 16])
def test_same_face_and_micro_triangle_as_pretess_and_direct(scene, rays, name, N):
    pre = db.method("pretess", N=N, threads=2)
    pre.prepare(scene)
    ref = db.method("direct", N=N, threads=2)
    ref.prepare(scene)
    m = db.method(name, N=N, threads=2)
    m.prepare(scene)
    a, p, d = m.trace(rays), pre.trace(rays), ref.trace(rays)
    assert a.hit.sum() > 2000
    np.testing.assert_array_equal(a.hit, p.hit)
    assert (a.hit == d.hit).mean() >= 0.999
    for other in (p, d):
        both = a.hit & other.hit
        ca, ea = _micro_cell(a.bary[both], N)
        co, eo = _micro_cell(other.bary[both], N)
        clear = (ea > 1e-6) & (eo > 1e-6)  # not on a micro-edge, where either side is right
        assert clear.mean() > 0.99
        np.testing.assert_array_equal(a.prim[both][clear], other.prim[both][clear])
        np.testing.assert_array_equal(ca[clear], co[clear])
        # t refined in double on the same micro-triangle: pretess's and direct's t to float
        # error (pretess's bitwise: the same micro_hit on the same triangle).
        dt = np.abs(a.t[both] - other.t[both])
        assert dt.max() <= 1e-6 * np.abs(other.t[both]).max()
    both = a.hit & p.hit
    ca, _ = _micro_cell(a.bary[both], N)
    cp, _ = _micro_cell(p.bary[both], N)
    same = (a.prim[both] == p.prim[both]) & (ca == cp)
    np.testing.assert_array_equal(a.t[both][same], p.t[both][same])


@needs_embree
@pytest.mark.parametrize("name", MICRO)
def test_float_t_without_refinement_is_within_float_error(scene, rays, name):
    m = db.method(name, N=9, threads=2, refine_t=False)
    m.prepare(scene)
    ref = db.method("direct", N=9, threads=2)
    ref.prepare(scene)
    a, d = m.trace(rays), ref.trace(rays)
    both = a.hit & d.hit
    assert both.sum() > 2000
    # float32 t: a few ulps of the ray's reach (|o| = 2.5), divided by |cos| of the hit (the
    # worst rays here are grazing: measured max 3.7e-6, p99 below 2e-7).
    dt = np.abs(a.t[both] - d.t[both])
    assert np.percentile(dt, 99) <= 3e-7 and dt.max() <= 1e-5


@needs_embree
@pytest.mark.parametrize("name", MICRO)
@pytest.mark.parametrize("packet", [1, 8])
def test_refinement_is_timed_apart_and_changes_no_answer(scene, rays, name, packet):
    # The refinement runs as its own pass (docs/timing.md): its seconds are reported, and the
    # refined answers are those of the one-pass mapping (t and normal in double on the
    # micro-triangle Embree named, so within float error of Embree's own and on the same
    # face), and no hit before t_min (0.3 here: the interval check runs in the refine pass).
    r = db.Rays.make(rays.origins, rays.directions, np.full(len(rays), 0.3), rays.t_max)
    exact = db.method(name, N=9, threads=2, refine_t=True, packet=packet)
    exact.prepare(scene)
    fast = db.method(name, N=9, threads=2, refine_t=False, packet=packet)
    fast.prepare(scene)
    a, f = exact.trace(r), fast.trace(r)
    assert a.stats["refine_s"] > 0 and "refine_s" not in f.stats
    assert (a.hit == f.hit).mean() >= 0.999
    both = a.hit & f.hit
    assert both.sum() > 2000 and (a.t[both] >= 0.3).all()
    assert (a.prim[both] == f.prim[both]).mean() >= 0.999
    assert np.percentile(np.abs(a.t[both] - f.t[both]), 99) <= 3e-7


@needs_embree
@pytest.mark.parametrize("name", NATIVE)
def test_every_packet_size_gives_the_same_hits(scene, rays, name):
    runs = []
    for packet in (1, 4, 8, 16):
        m = db.method(name, N=6, threads=2, packet=packet)
        m.prepare(scene)
        # A ray count that is no multiple of 16: the last packet is partly empty.
        runs.append(m.trace(rays.origins[:3001], rays.directions[:3001]))
    for other in runs[1:]:
        for field in ("prim", "t", "bary", "normal"):
            np.testing.assert_array_equal(getattr(runs[0], field), getattr(other, field))


@needs_embree
@pytest.mark.parametrize("name", MICRO)
@pytest.mark.parametrize("N", [7, 37])
def test_leak_rays_name_pretess_face_and_micro_triangle(scene, name, N):
    """On the leak benchmark's two ray families (from the inside point: uniform directions,
    and through the welded grid's vertices), every common hit is pretess's: the same base face
    and micro-triangle off micro-edges (on an edge either side is right), and t within float
    error on every common hit (a vertex ray's hit is that vertex, whichever triangle)."""
    c = np.asarray(scene.meta["inside_point"], float)
    d = np.random.default_rng(5).normal(size=(20000, 3))
    v = leaks._vertex_targets(scene, N, 20000) - c
    dirs = np.concatenate([d, v])
    o = np.repeat(c[None], len(dirs), 0)
    pre = db.method("pretess", N=N, threads=2)
    pre.prepare(scene)
    m = db.method(name, N=N, threads=2)
    m.prepare(scene)
    a, p = m.trace(o, dirs), pre.trace(o, dirs)
    uniform = np.arange(len(dirs)) < len(d)
    assert a.hit[uniform].all() and p.hit[uniform].all()
    both = a.hit & p.hit
    assert both[~uniform].mean() > 0.9  # Embree's robust mode misses a few vertices
    ca, ea = _micro_cell(a.bary[both], N)
    cp, ep = _micro_cell(p.bary[both], N)
    clear = (ea > 1e-6) & (ep > 1e-6) & uniform[both]
    assert clear.sum() > 0.99 * uniform.sum()
    np.testing.assert_array_equal(a.prim[both][clear], p.prim[both][clear])
    np.testing.assert_array_equal(ca[clear], cp[clear])
    dt = np.abs(a.t[both] - p.t[both])
    assert dt.max() <= 1e-6 * np.abs(p.t[both]).max()


@needs_embree
@pytest.mark.parametrize("name", NATIVE)
def test_rays_from_inside_the_icosphere_all_hit(scene, name):
    c = np.asarray(scene.meta["inside_point"], float)
    d = np.random.default_rng(3).normal(size=(20000, 3))
    m = db.method(name, N=16, threads=2)
    m.prepare(scene)
    h = m.trace(np.repeat(c[None], len(d), 0), d)
    if name == "embreesubdiv":
        # Embree's displaced tessellation has cracks along the base edges (docs/embree.md:
        # 1-2 of 20,000 such rays miss at N = 4, 16, 23, 64): few, and only there.
        miss = ~h.hit
        assert miss.sum() <= 5
        ref = db.method("direct", N=16, threads=2)
        ref.prepare(scene)
        b = ref.trace(np.repeat(c[None], len(d), 0), d).bary[miss]
        w = np.column_stack([1 - b.sum(axis=1), b])
        assert np.all(w.min(axis=1) < 1e-4), w
    else:
        assert h.hit.all()


@needs_embree
@pytest.mark.parametrize("name", MICRO)
@pytest.mark.xfail(strict=True, reason="Embree's robust mode is not watertight at vertices "
                   "(RenderKit/embree issues #174, #181, #381): 24 of the 5,292 rays from the "
                   "centre through the level-23 grid vertices miss, as for pretess")
def test_rays_through_the_grid_vertices_all_hit(scene, name):
    c = np.asarray(scene.meta["inside_point"], float)
    v = leaks._vertex_targets(scene, 23, 10**6)
    m = db.method(name, N=23, threads=2)
    m.prepare(scene)
    h = m.trace(np.repeat(c[None], len(v), 0), v - c)
    assert h.hit.all(), f"{(~h.hit).sum()} of {len(v)} miss"


@needs_embree
def test_subdiv_hits_lie_on_embrees_sphere_tessellation(scene, rays):
    # The icosphere's displaced surface is the unit sphere; Embree's tessellation points lie on
    # it, its flat micro-triangles inside it by at most their sagitta.
    m = db.method("embreesubdiv", N=16, threads=2)
    st = m.prepare(scene)
    h = m.trace(rays)
    r = np.linalg.norm(h.points(rays)[h.hit], axis=1)
    assert h.hit.sum() > 2000
    assert r.max() <= 1 + 1e-6 and r.min() >= 1 - 2e-3
    assert (1 - r).mean() > 1e-5  # not the sphere itself: a tessellation of it
    # About 1.5 N^2 micro-triangles a face: three quads of (N/2)^2 each, (N/2 + 1)^2 points
    # (at N = 16 the callback sees each once per face; at larger N Embree evaluates its
    # internal sub-grids' borders twice, so the count is no longer the points').
    assert st.extra["displaced_points"] == 20 * 3 * (16 // 2 + 1) ** 2
    b = h.bary[h.hit]
    assert np.all(b >= 0) and np.all(b.sum(axis=1) <= 1 + 1e-9)


@needs_embree
@pytest.mark.parametrize("name", NATIVE)
def test_memory_is_measured_and_guarded(scene, name, monkeypatch):
    small, big = db.method(name, N=4, threads=1), db.method(name, N=16, threads=1)
    s, b = small.prepare(scene), big.prepare(scene)
    assert 0 < s.extra["embree_bytes"] < b.extra["embree_bytes"]
    assert b.extra["embree_peak_bytes"] >= b.extra["embree_bytes"]
    assert big.memory_bytes() > b.extra["embree_bytes"]  # plus the scene and mapping arrays
    monkeypatch.setattr(native, "available_bytes", lambda: 200_000)
    with pytest.raises(native.EmbreeMemoryError, match="lower N"):
        db.method(name, N=64, threads=1).prepare(scene)


@needs_embree
def test_bad_parameters_name_the_field(scene):
    for bad, field in (({"packet": 3}, "packet"), ({"quality": "ultra"}, "quality"),
                       ({"robust": "yes"}, "robust"), ({"N": 5000}, "N")):
        with pytest.raises(ValueError, match=field):
            db.method("embreesubdiv", **bad)
    with pytest.raises(ValueError, match="unknown parameter"):
        db.method("embreesubdiv", refine_t=True)
    m = db.method("embree", N=2)
    m.prepare(scene)
    with pytest.raises(ValueError, match="t_min"):
        m.trace(np.zeros((1, 3)), np.ones((1, 3)), t_min=[-np.inf])


@needs_embree
def test_the_extensions_report_the_system_embree():
    for name in NATIVE:
        v = registry.get(name)._ext.embree_version()
        assert v.startswith("3."), v
        assert v in registry.get(name).description


def test_unavailable_methods_say_why_and_how_to_install(monkeypatch):
    cls = registry.get("embreegrid")
    monkeypatch.setattr(cls, "available", False)
    monkeypatch.setattr(cls, "unavailable_reason", "no Embree; install it with `apt-get "
                        "install libembree-dev`")
    assert "libembree-dev" in registry.unavailable_reason("embreegrid")
    with pytest.raises(MethodUnavailableError, match="embreegrid: unavailable: .*libembree-dev"):
        db.method("embreegrid", N=4)
    from dispbench.testing import check_method

    with pytest.raises(MethodUnavailableError):
        check_method("embreegrid")
    text = native.describe("grids", None, "because")
    assert "UNAVAILABLE: because" in text
    monkeypatch.delenv(native.DISABLE_ENV, raising=False)
    _, why = native.load_extension("dispbench.methods.embree", "_no_such_extension")
    assert native.INSTALL_COMMAND in why


def test_the_worker_writes_an_unavailable_row(monkeypatch, tmp_path):
    import json

    from dispbench.harness import worker

    cls = registry.get("embree")
    monkeypatch.setattr(cls, "available", False)
    monkeypatch.setattr(cls, "unavailable_reason", "install it with `apt-get install x`")
    # A run job fails at its first step here (no reference cached): make creation come first.
    monkeypatch.setattr(worker, "run_config", lambda job: registry.create("embree", N=4) and {})
    job = tmp_path / "job.json"
    job.write_text(json.dumps({"kind": "run"}))
    out = tmp_path / "out.json"
    assert worker.main([str(job), str(out)]) == 0
    row = json.loads(out.read_text())
    assert row["status"] == "unavailable" and "apt-get install x" in row["reason"]


@pytest.mark.parametrize("name", NATIVE)
def test_float32_world_limits_are_checked(name: str) -> None:
    """The native methods take world coordinates in float32 (no scene-centred frame): a ray
    from 1e3 scene radii still hits at the right t, one from 1e5 is refused by name, and a
    scene centred 1e6 of its sizes from the origin is refused at prepare."""
    sc = db.scene("icosphere")
    m = db.method(name, N=8, threads=1)
    m.prepare(sc)
    d = np.array([[-1.0, 0.0, 0.0]])
    h = m.trace(np.array([[1e3, 0.01, 0.02]]), d)
    assert h.hit[0] and abs(h.t[0] - 1e3 + 0.998) < 0.01
    with pytest.raises(ValueError, match=r"origins\[0\]: .*beyond 2\^10: a float32 origin"):
        m.trace(np.array([[1e5, 0.01, 0.02]]), d)
    far = db.Scene(sc.vertices + 1e6, sc.faces, sc.normals,
                   displacement={"type": "constant", "value": 0.0})
    with pytest.raises(ValueError, match="takes world coordinates in float32"):
        db.method(name, N=8, threads=1).prepare(far)
