"""`hier` (issue 12): the same level-N micro-surface as `direct`, through a quadtree per face.

The oracle is brute force over every level-N micro-triangle, built here in numpy (heights from
the scene's evaluators, positions, normals and the snapping of edges towards coarser faces
recomputed independently), so the traversal is never tested against itself.
"""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db
from dispbench.datasets import raysets
from dispbench.methods.hier.method import PRETESS_BYTES_PER_TRI
from dispbench.methods.pretess.method import BVH_BYTES_PER_TRI, EMBREE_TRIANGLE_BYTES

from brute import brute_force, height
from conftest import inside_rays, sphere_rays
from meshes import level_cells, tilted_icosphere, wavy_sheet


def _adjacency(faces: np.ndarray) -> np.ndarray:
    """(F,3): the face across the edge opposite each corner, -1 on a border."""
    owner: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for f, tri in enumerate(faces):
        for c in range(3):
            a, b = int(tri[(c + 1) % 3]), int(tri[(c + 2) % 3])
            owner.setdefault((min(a, b), max(a, b)), []).append((f, c))
    adj = np.full(faces.shape, -1)
    for sides in owner.values():
        if len(sides) == 2:
            (f, c), (g, e) = sides
            adj[f, c], adj[g, e] = g, f
    return adj


def micro_surface(scene: db.Scene, levels: np.ndarray, analytic: bool):
    """Every micro-triangle of the per-face levels: (T,3,3) corners and (T,) face.

    Heights: the numpy formulas of tests/brute.py when ``analytic`` (sphere, constant, sum,
    scale), else the scene's evaluators. A point on an edge towards a coarser neighbour is
    replaced by the neighbour's nearest point (rounded half up), as the conforming rule says.
    """
    V, F, Nrm = scene.vertices, scene.faces, scene.normals
    adj = _adjacency(F)
    tris, face_of = [], []
    for f in range(len(F)):
        N = int(levels[f])
        g = level_cells(N).reshape(-1, 3)
        w = g / N
        P = w @ V[F[f]]
        n = w @ Nrm[F[f]]
        for e in range(3):  # the edge opposite corner e: grid points with g[e] == 0
            nb = adj[f, e]
            Ne = N if nb < 0 else min(N, int(levels[nb]))
            on = (g[:, e] == 0) & (np.count_nonzero(g == 0, axis=1) == 1)
            if Ne >= N or not on.any():
                continue
            a, b = (e + 1) % 3, (e + 2) % 3
            va, vb = F[f, a], F[f, b]
            lo_c, hi_c = (a, b) if va < vb else (b, a)
            v_lo, v_hi = F[f, lo_c], F[f, hi_c]
            steps = g[on, hi_c]  # fine steps from the lower vertex
            coarse = (2 * steps * Ne + N) // (2 * N)
            wl, wh = (Ne - coarse) / Ne, coarse / Ne
            P[on] = wl[:, None] * V[v_lo] + wh[:, None] * V[v_hi]
            n[on] = wl[:, None] * Nrm[v_lo] + wh[:, None] * Nrm[v_hi]
        if analytic:
            h = height(scene.displacement, P, n)
        else:
            h = scene.heights(np.full(len(w), f, np.int32), w)
        tris.append((P + h[:, None] * n).reshape(-1, 3, 3))
        face_of.append(np.full(N * N, f))
    T, fo = np.concatenate(tris), np.concatenate(face_of)
    # Snapped edges repeat points: their zero-area micro-triangles are hit by no ray (the
    # watertight test rejects det = 0), but brute force's division would report t = -0.
    area = np.linalg.norm(np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]), axis=1)
    return T[area > 0], fo[area > 0]


def _hier(N, **kw) -> db.Method:
    return db.method("hier", N=N, threads=2, **kw)


def assert_matches_brute(h, tris, face_of, o, d, min_hits: float = 0.2) -> None:
    """Hit/miss identical, t to 1e-9 relative, the face identical except on a base edge."""
    t_ref, i_ref = brute_force(tris, o, d)
    assert h.stats["overruns"] == 0
    ref_hit = np.isfinite(t_ref)
    np.testing.assert_array_equal(h.hit, ref_hit)
    both = ref_hit & h.hit
    assert both.sum() >= min_hits * len(o)
    np.testing.assert_allclose(h.t[both], t_ref[both], rtol=1e-9, atol=1e-12)
    other = both & (h.prim != face_of[np.maximum(i_ref, 0)])
    if other.any():
        # Only a hit on a base edge (a micro-triangle edge shared by two faces) may name
        # either face.
        b = h.bary[other]
        a = 1 - b.sum(axis=1)
        assert np.all(np.minimum(a, b.min(axis=1)) < 1e-7), h.bary[other][:5]
    np.testing.assert_allclose(np.linalg.norm(h.normal[both], axis=1), 1.0, atol=1e-9)


def _vertex_rays(tris: np.ndarray, n: int, seed: int, sheet: tuple[float, float] | None = None):
    """Rays aimed exactly at micro-triangle corners (grid points, edge points, vertices) so
    that they pierce the surface there: from near the centre of a closed, star-shaped scene,
    or from below an open height-field sheet (``sheet``: the (lo, hi) range of x and y kept,
    away from the border). A ray that only touches a surface at one point is a measure-zero
    tie that brute force's edge tolerance calls a hit and the watertight test need not."""
    rng = np.random.default_rng(seed)
    keep = np.arange(len(tris))
    if sheet is not None:
        xy = tris[..., :2]
        keep = keep[np.all((xy > sheet[0]) & (xy < sheet[1]), axis=(1, 2))]
    tri = keep[rng.integers(0, len(keep), n)]
    pts = tris[tri, rng.integers(0, 3, n)]
    if sheet is None:
        o = rng.uniform(-0.05, 0.05, size=(n, 3))
    else:
        o = pts + np.column_stack([rng.uniform(-0.3, 0.3, (n, 2)), np.full(n, -3.0)])
    return o, pts - o


def _grazing_rays(scene: db.Scene, n: int, seed: int):
    r = raysets.grazing(scene, n, max_angle_deg=3.0, seed=seed)
    return r.origins, r.directions


SCENES = {
    "tilted-icosphere": tilted_icosphere,
    "tilted-icosphere-25": lambda: tilted_icosphere(seed=3, max_tilt_deg=25.0),
    "wavy-sheet": wavy_sheet,
    "icosphere": lambda: db.scene("icosphere"),
}


# Open height-field sheets: vertex rays from below, corners inside this x, y range only.
BORDER = {"wavy-sheet": (-0.95, 0.95), "texture-plane": (0.05, 0.95)}


SLOW = pytest.mark.slow


@pytest.mark.parametrize("scene_name", list(SCENES))
@pytest.mark.parametrize("N, leaf", [
    (1, 1), (3, 1), (3, 2), (6, 2), (8, 8),
    pytest.param(12, 4, marks=SLOW), pytest.param(17, 1, marks=SLOW),
    pytest.param(17, 2, marks=SLOW),
    pytest.param(17, 8, marks=SLOW),
])
def test_hier_equals_brute_force(scene_name, N, leaf, rng_seed):
    """Random, vertex-aimed and grazing rays on twisted-normal meshes, for leaves from one cell
    (a full tree) to eight cells a side."""
    scene = SCENES[scene_name]()
    levels = np.full(scene.num_faces, N)
    tris, face_of = micro_surface(scene, levels, analytic=True)
    o1, d1 = sphere_rays(400, rng_seed + N)
    o2, d2 = _vertex_rays(tris, 200, rng_seed + 7 * N, BORDER.get(scene_name))
    o3, d3 = _grazing_rays(scene, 200, rng_seed + 11 * N)
    o, d = np.concatenate([o1, o2, o3]), np.concatenate([d1, d2, d3])
    m = _hier(N, leaf=leaf, budget=1.0)
    m.prepare(scene)
    assert_matches_brute(m.trace(o, d), tris, face_of, o, d)


@pytest.mark.parametrize("lo, hi", [(1, 5), pytest.param(2, 13, marks=SLOW)])
@pytest.mark.parametrize("scene_name", ["tilted-icosphere", "wavy-sheet"])
def test_per_face_levels_equal_brute_force(scene_name, lo, hi, rng_seed):
    """Random per-face N: snapped edge points included in the leaf bounds, nothing missed."""
    scene = SCENES[scene_name]()
    levels = np.random.default_rng(rng_seed + hi).integers(lo, hi + 1, scene.num_faces)
    tris, face_of = micro_surface(scene, levels, analytic=True)
    o1, d1 = sphere_rays(500, rng_seed + lo)
    o2, d2 = _vertex_rays(tris, 300, rng_seed + hi, BORDER.get(scene_name))
    o, d = np.concatenate([o1, o2]), np.concatenate([d1, d2])
    for leaf in (1, 4):
        m = _hier(levels.astype(np.int32), leaf=leaf, budget=1.0)
        m.prepare(scene)
        assert_matches_brute(m.trace(o, d), tris, face_of, o, d)


DISPLACED = {
    # smoothing + noise (bumpy), the smoothing alone, a texture, and the combinators.
    "bumpy": lambda: db.scene("bumpy"),
    "icosphere-smooth": lambda: db.scene("icosphere-smooth"),
    "texture-plane": lambda: db.scene("texture-plane", cells=3, tiles=2, texels=16),
    "noise-scaled": lambda: _tilted_with({
        "type": "scale", "factor": 0.5,
        "of": {"type": "noise", "amplitude": 0.1, "frequency": 3.0, "octaves": 3}}),
    "turbulence": lambda: _tilted_with({
        "type": "noise", "amplitude": 0.08, "frequency": 2.0, "octaves": 2, "turbulence": True}),
}


def _tilted_with(spec: dict) -> db.Scene:
    base = tilted_icosphere()
    return db.Scene(base.vertices, base.faces, base.normals, displacement=spec)


@pytest.mark.parametrize("scene_name", list(DISPLACED))
@pytest.mark.parametrize("N", [2, 5, pytest.param(9, marks=SLOW)])
def test_every_displacement_type_equals_brute_force(scene_name, N, rng_seed):
    scene = DISPLACED[scene_name]()
    levels = np.full(scene.num_faces, N)
    tris, face_of = micro_surface(scene, levels, analytic=False)
    c = scene.vertices.mean(axis=0)
    R = np.linalg.norm(scene.vertices - c, axis=1).max()
    o, d = sphere_rays(500, rng_seed + N, radius=2.5 * R, spread=0.5 * R)
    o = o + c
    o2, d2 = _vertex_rays(tris, 200, rng_seed + N, BORDER.get(scene_name))
    o, d = np.concatenate([o, o2]), np.concatenate([d, d2])
    m = _hier(N, leaf=2, budget=1.0)
    m.prepare(scene)
    assert_matches_brute(m.trace(o, d), tris, face_of, o, d, min_hits=0.1)


@pytest.mark.parametrize("scene_name", ["icosphere", "tilted-icosphere", "wavy-sheet"])
@pytest.mark.parametrize("N, budget", [(1, 0.01), (4, 0.01), (16, 0.01), (64, 0.01),
                                       (100, 0.01), (64, 0.001), (100, 0.0005)])
def test_hier_equals_direct_where_direct_is_exact(scene_name, N, budget, rng_seed):
    """Same first hit as direct: hit/miss, t to 1e-12 of the scene size, the face except on a
    base edge. Where direct disagrees with brute force (a case the walk does not search, see
    docs/methods.md), hier is held to brute force instead; that only happens on twisted meshes. The
    small budgets cap the depth, so leaves are wide and descended on the fly rather than
    scanned."""
    scene = SCENES[scene_name]()
    o, d = sphere_rays(3000, rng_seed + N)
    a = db.method("direct", N=N, threads=2)
    a.prepare(scene)
    b = _hier(N, budget=budget)
    st = b.prepare(scene)
    if budget < 0.01 and scene.num_faces * N * N > 0:
        assert st.extra["max_leaf"] > 4  # the descent path, not the scan
    ha, hb = a.trace(o, d), b.trace(o, d)
    assert hb.stats["overruns"] == 0
    same = ha.hit == hb.hit
    hh = ha.hit & hb.hit
    same[hh] &= np.abs(ha.t[hh] - hb.t[hh]) <= 1e-12 * scene.size
    if not same.all():
        # The differing rays against brute force (small N only: the oracle is O(N^2 F)).
        assert N <= 17, f"{(~same).sum()} rays differ from direct at N={N}"
        tris, face_of = micro_surface(scene, np.full(scene.num_faces, N), analytic=True)
        k = ~same
        t_ref, _ = brute_force(tris, o[k], d[k])
        np.testing.assert_array_equal(hb.hit[k], np.isfinite(t_ref))
        np.testing.assert_allclose(hb.t[k][hb.hit[k]], t_ref[np.isfinite(t_ref)], rtol=1e-9)
        assert (~same).mean() < 1e-2
    both = ha.hit & hb.hit & same
    diff = both & (ha.prim != hb.prim)
    b_ = hb.bary[diff]
    assert np.all(np.minimum(1 - b_.sum(axis=1), b_.min(axis=1)) < 1e-7)
    np.testing.assert_allclose(hb.bary[both & ~diff], ha.bary[both & ~diff], atol=1e-9)
    np.testing.assert_allclose(hb.normal[both & ~diff], ha.normal[both & ~diff], atol=1e-9)


@pytest.mark.parametrize("N", [1, 4, 100, 1000])
def test_watertight_from_inside(N, rng_seed):
    """10^5 rays from inside the closed displaced icosphere never leak."""
    scene = db.scene("icosphere")
    n = 100_000
    o, d = inside_rays(n, rng_seed + N)
    m = _hier(N)
    m.prepare(scene)
    h = m.trace(o, d)
    assert h.stats["overruns"] == 0
    assert h.hit.all(), f"{(~h.hit).sum()} of {n} rays leaked at N={N}"


@pytest.mark.parametrize("lo, hi", [(1, 6), (3, 40)])
def test_per_face_levels_do_not_leak(lo, hi, rng_seed):
    scene = db.scene("icosphere", subdivisions=1)
    N = np.random.default_rng(rng_seed).integers(lo, hi + 1, scene.num_faces).astype(np.int32)
    rng = np.random.default_rng(rng_seed)
    n = 100_000
    m = _hier(N, leaf=4)
    m.prepare(scene)
    h = m.trace(rng.uniform(-0.4, 0.4, size=(n, 3)), rng.normal(size=(n, 3)))
    assert h.stats["overruns"] == 0
    assert h.hit.all(), f"{(~h.hit).sum()} rays leaked"


@pytest.mark.parametrize("N", [1, 4, 16, 64, 256, 1000])
@pytest.mark.parametrize("budget", [0.01, 0.002])
def test_node_storage_within_budget(N, budget):
    """Node bytes never exceed budget x pretess's bytes per micro-triangle x micro-triangles;
    memory_bytes adds the base mesh, BVH and per-face records on top."""
    assert PRETESS_BYTES_PER_TRI == EMBREE_TRIANGLE_BYTES + BVH_BYTES_PER_TRI
    scene = db.scene("icosphere")
    m = _hier(N, budget=budget)
    st = m.prepare(scene)
    micro = scene.num_faces * N * N
    assert 0 <= m.node_bytes() <= budget * PRETESS_BYTES_PER_TRI * micro
    assert st.extra["node_bytes"] == m.node_bytes()
    assert m.memory_bytes() > m.node_bytes()
    assert st.micro_triangles == micro


@pytest.mark.parametrize("N, K", [(64, 4), (256, 6), (1024, 8)])
def test_default_layout_keeps_leaves_of_four(N, K):
    """At the default budget the 6-byte node boxes leave room for leaves of 4 cells a side:
    the depth grows with log N (the cells per ray stay flat) within 1 % of pretess."""
    m = _hier(N)
    st = m.prepare(db.scene("icosphere"))
    assert (st.extra["max_depth"], st.extra["max_leaf"]) == (K, 4)
    assert m.node_bytes() <= 0.01 * PRETESS_BYTES_PER_TRI * 20 * N * N


def test_budget_too_small_for_the_widest_leaf():
    with pytest.raises(ValueError, match="budget: too small for face 0 at N = 5000"):
        _hier(5000, budget=1e-6).prepare(db.scene("icosphere"))


@pytest.mark.parametrize("kw, match", [
    ({"leaf": 0}, "leaf"), ({"leaf": 65}, "leaf"), ({"leaf": 2.0}, "leaf"),
    ({"leaf": True}, "leaf"), ({"budget": 0}, "budget"), ({"budget": 1.5}, "budget"),
    ({"budget": float("nan")}, "budget"), ({"budget": "1%"}, "budget"),
    ({"threads": -1}, "threads"), ({"N": 0}, "N"), ({"depth": 3}, "unknown parameter"),
])
def test_bad_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        db.method("hier", **kw)


def test_counters_and_thread_independence(rng_seed):
    """Per-ray counters; the same answers bitwise on 1 and 2 threads."""
    scene = tilted_icosphere()
    o, d = sphere_rays(2000, rng_seed)
    a = db.method("hier", N=64, threads=1)
    b = db.method("hier", N=64, threads=2)
    a.prepare(scene)
    b.prepare(scene)
    ha, hb = a.trace(o, d), b.trace(o, d)
    np.testing.assert_array_equal(ha.t, hb.t)
    np.testing.assert_array_equal(ha.prim, hb.prim)
    for k in ("cells", "nodes", "subs", "leaves", "faces"):
        assert ha.counters[k].shape == (2000,)
        np.testing.assert_array_equal(ha.counters[k], hb.counters[k])
    assert (ha.counters["cells"][ha.hit] >= 1).all()
    assert ha.counters["cells"].mean() < 64  # far fewer than a flat walk would visit


def test_cells_nodes_plot(tmp_path):
    """The cells + nodes figure draws from runs.csv rows and names the suite when they lack."""
    import json

    import matplotlib.image as mpimg
    import pandas as pd

    from dispbench.harness.figures import FIGURES, make_figure
    from dispbench.harness.figures.common import FigureContext, ResultsMissing
    from dispbench.harness.figures.plot_cells_nodes import NAME

    assert NAME in FIGURES
    ctx = FigureContext(results_dir=tmp_path / "results", out_dir=tmp_path / "figures",
                        progress=False, formats=("png",), dpi=50)
    with pytest.raises(ResultsMissing, match="make bench"):
        make_figure(NAME, ctx)
    ctx.runs_csv.parent.mkdir(parents=True)
    # The columns that name a row's experiment (tables.load_frame) and little else.
    ident = {"scene_params": "{}", "rayset_params": "{}", "date": "2026-01-01T00:00:00Z"}
    pd.DataFrame([{"method": "pretess", "knob": "N", "knob_value": 4, "params": '{"N":4}',
                   "scene": "icosphere", "rayset": "primary", "status": "ok", **ident}]
                 ).to_csv(ctx.runs_csv, index=False)
    with pytest.raises(ResultsMissing, match="suite paper"):
        make_figure(NAME, ctx)
    rows = []
    for N in (16, 64, 256, 1024):
        for method, counters in (("direct", {"mean_cells": 0.27 * N}),
                                 ("hier", {"mean_cells": 6.5, "mean_nodes": 10 + 5 * np.log2(N),
                                           "mean_subs": 90.0}),
                                 ("march", {"mean_steps": 0.3 * N})):
            rows.append({"method": method, "knob": "N", "knob_value": N,
                         "params": json.dumps({"N": N}), "scene": "icosphere",
                         "rayset": "primary", "status": "ok", **ident, **counters})
    pd.DataFrame(rows).to_csv(ctx.runs_csv, index=False)
    (png,) = make_figure(NAME, ctx)
    img = mpimg.imread(png)
    assert img[..., :3].std() > 0.02


def test_axis_aligned_far_and_clipped_rays(rng_seed):
    """Directions with zero components (infinite slab reciprocals), origins 10^4 away, and
    t ranges that cut the first hit: the same answers as direct, or, where direct differs
    (measured: one +z ray of 1,800 on which direct takes a farther hit), as brute force."""
    scene = tilted_icosphere()
    rng = np.random.default_rng(rng_seed)
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    d1 = np.repeat(axes, 200, axis=0)
    o1 = rng.uniform(-0.6, 0.6, size=(len(d1), 3)) - 3 * d1
    o2, d2 = sphere_rays(600, rng_seed, radius=1e4, spread=0.5)
    o, d = np.concatenate([o1, o2]), np.concatenate([d1, d2])
    a = db.method("direct", N=24, threads=2)
    b = _hier(24, leaf=4, budget=0.05)
    a.prepare(scene)
    b.prepare(scene)
    tris, _ = micro_surface(scene, np.full(scene.num_faces, 24), analytic=True)
    for tmin, tmax in ((0.0, np.inf), (2.9, np.inf), (0.0, 3.0)):
        ha, hb = a.trace(o, d, tmin, tmax), b.trace(o, d, tmin, tmax)
        assert hb.stats["overruns"] == 0
        same = ha.hit == hb.hit
        hh = ha.hit & hb.hit
        same[hh] &= np.abs(ha.t[hh] - hb.t[hh]) <= 1e-12 * ha.t[hh]
        assert (~same).sum() <= 2
        k = ~same
        t_ref, _ = brute_force(tris, o[k], d[k], np.full(k.sum(), tmin), np.full(k.sum(), tmax))
        np.testing.assert_array_equal(hb.hit[k], np.isfinite(t_ref))
        np.testing.assert_allclose(hb.t[k][hb.hit[k]], t_ref[np.isfinite(t_ref)], rtol=1e-9)
        assert np.all(hb.t[hb.hit] >= tmin)
        assert np.all(hb.t[hb.hit] <= tmax)
