"""cache: hits equal direct's and brute force's at every budget (one face up to all), the
budget is never exceeded, bad budgets are refused, ray order changes the tessellation count,
threads agree; and the ray-order and bounce ray sets it is measured with."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db
from dispbench.datasets import make_rays
from dispbench.datasets.raysets import reorder, tile_order
from dispbench.datasets.secondary import offset_extent, spawn
from dispbench.harness.references import rayset_id
from dispbench.harness.suite import Named
from dispbench.methods.cache import _cache

from brute import brute_force, micro_mesh  # tests/ is on sys.path (no package)
from conftest import shared_scene, sphere_rays
from meshes import square_grid, tilted_icosphere, wavy_sheet


def _budget_mb(N: int, faces: int) -> float:
    """A budget of exactly ``faces`` faces at level N."""
    return faces * _cache.face_slot_bytes(N) / 1e6


def _rays(scene: db.Scene, n: int = 1500, seed: int = 5) -> db.Rays:
    o, d = sphere_rays(n, seed, radius=2.5 * scene.size)
    return db.Rays.make(o, d)


@pytest.fixture(scope="module")
def ico():
    return db.scene("icosphere", subdivisions=1)  # 80 faces, so there is something to evict


@pytest.mark.parametrize("faces", [1, 2, 7, 80])
@pytest.mark.parametrize("N", [3, 16])
def test_hits_equal_direct_at_every_budget(ico, N, faces):
    rays = _rays(ico)
    d = db.method("direct", N=N, threads=1)
    d.prepare(ico)
    ref = d.trace(rays)
    c = db.method("cache", N=N, budget_mb=_budget_mb(N, faces), threads=1)
    c.prepare(ico)
    h = c.trace(rays)
    assert ref.hit.mean() > 0.3
    # The same micro-triangle from the same double corners through the same watertight test:
    # identical numbers, not merely close.
    np.testing.assert_array_equal(h.prim, ref.prim)
    np.testing.assert_array_equal(h.t, ref.t)
    np.testing.assert_array_equal(h.bary, ref.bary)
    np.testing.assert_array_equal(h.normal, ref.normal)
    assert h.stats["peak_bytes"] <= c.budget_bytes
    if faces == 1:
        assert h.stats["evictions"] > 0 and h.stats["peak_bytes"] == _cache.face_slot_bytes(N)


@pytest.mark.parametrize("faces", [1, 80])
@pytest.mark.parametrize("make", [tilted_icosphere, wavy_sheet])
def test_matches_brute_force_on_twisted_normals(make, faces):
    # Tilted normals make twisted walls, where micro-triangles poke out of their columns:
    # cache intersects every micro-triangle of each face whose box and slabs are hit (they
    # bound the hull of the shell corners), so it is exact.
    scene = make()
    N = 4
    rays = _rays(scene, 800, seed=9)
    c = db.method("cache", N=N, budget_mb=_budget_mb(N, faces), threads=1)
    c.prepare(scene)
    h = c.trace(rays)
    tris, face_of, bary = micro_mesh(scene, N)
    t, idx = brute_force(tris, rays.origins, rays.directions)
    hit = np.isfinite(t)
    assert hit.mean() > 0.3
    # Moller-Trumbore with a 1e-12 edge slack against the watertight test: rays within rounding
    # of an edge may pick the other triangle of the edge (same t), never a different depth.
    assert (h.hit == hit).mean() >= 0.999
    both = h.hit & hit
    np.testing.assert_allclose(h.t[both], t[both], rtol=1e-9)
    assert (h.prim[both] == face_of[idx[both]]).mean() >= 0.999
    # Base barycentrics of the hit point agree with brute force's corner interpolation.
    same = both & (h.prim == np.where(hit, face_of[np.maximum(idx, 0)], -1))
    P = rays.origins[same] + t[same, None] * rays.directions[same]
    A, B, C = (tris[idx[same], k] for k in range(3))
    area = np.linalg.norm(np.cross(B - A, C - A), axis=1)
    wa = np.linalg.norm(np.cross(B - P, C - P), axis=1) / area
    wb = np.linalg.norm(np.cross(C - P, A - P), axis=1) / area
    wc = 1 - wa - wb
    g = bary[idx[same]]
    expect = wa[:, None] * g[:, 0, 1:] + wb[:, None] * g[:, 1, 1:] + wc[:, None] * g[:, 2, 1:]
    np.testing.assert_allclose(h.bary[same], expect, atol=1e-6)


def test_bumpy_equals_direct():
    # Noise and the smoothing displacement (brute.py evaluates neither): against direct.
    scene = shared_scene("bumpy")
    N = 5
    rays = _rays(scene, 1500, seed=4)
    d = db.method("direct", N=N, threads=1)
    d.prepare(scene)
    c = db.method("cache", N=N, budget_mb=_budget_mb(N, 1), threads=1)
    c.prepare(scene)
    a, b = c.trace(rays), d.trace(rays)
    assert b.hit.mean() > 0.3
    np.testing.assert_array_equal(a.prim, b.prim)
    np.testing.assert_array_equal(a.t, b.t)


def test_rays_through_grid_points_and_t_ranges(ico):
    # Rays aimed exactly at level-N grid points (shared by up to six micro-triangles and, on
    # base edges and vertices, by several faces), with finite t ranges cutting some hits.
    # The aimed point is at t = 1 and nothing on the convex sphere lies before it.
    N = 4
    tris, _, _ = micro_mesh(ico, N)
    pts = tris.reshape(-1, 3)[::3]
    rng = np.random.default_rng(2)
    o = pts * 3.0 + rng.normal(size=pts.shape) * 0.2
    tmax = np.where(rng.random(len(o)) < 0.3, 0.5, np.inf)
    rays = db.Rays.make(o, pts - o, 0.0, tmax)
    c = db.method("cache", N=N, budget_mb=_budget_mb(N, 2), threads=1)
    c.prepare(ico)
    a = c.trace(rays)
    full = tmax == np.inf
    assert np.all(a.hit[full])
    np.testing.assert_allclose(a.t[full], 1.0, rtol=0, atol=1e-12)
    assert not a.hit[~full].any()  # and stops short when t_max says so


def test_budget_never_exceeded_and_counters_add_up(ico):
    rays = _rays(ico, 3000, seed=1)
    N = 8
    slot = _cache.face_slot_bytes(N)
    for faces in (1, 3, 10, 40, 500):
        for threads in (1, 2):
            if faces < threads:
                continue
            budget = faces * slot + slot // 2  # not a whole number of faces
            c = db.method("cache", N=N, budget_mb=budget / 1e6, threads=threads)
            c.prepare(ico)
            h = c.trace(rays)
            s = h.stats
            assert c.budget_bytes == int(budget / 1e6 * 1e6)
            assert 0 < s["peak_bytes"] <= c.budget_bytes, (faces, threads, s)
            assert s["peak_bytes"] % slot == 0
            assert s["tessellations"] == int(h.counters["tessellated"].sum())
            assert s["evictions"] == s["tessellations"] - s["peak_bytes"] // slot
            assert np.all(h.counters["tessellated"] <= h.counters["faces"])
            assert 0.0 <= s["tess_share"] <= 1.0
            if faces >= ico.num_faces:
                # Each thread's cache tessellates what its own rays reach.
                assert s["evictions"] == 0 and s["tessellations"] <= threads * ico.num_faces
            # memory_bytes reports the peak on top of the base mesh and shell BVH.
            assert c.memory_bytes() >= s["peak_bytes"]


def test_each_trace_starts_cold(ico):
    rays = _rays(ico, 500)
    c = db.method("cache", N=4, threads=1)
    c.prepare(ico)
    a, b = c.trace(rays), c.trace(rays)
    timed = ("tess_share", "tess_ns_per_tri")  # wall-clock stats differ between traces
    assert a.stats == {**b.stats, **{k: a.stats[k] for k in timed}}
    np.testing.assert_array_equal(a.counters["tessellated"], b.counters["tessellated"])


@pytest.mark.parametrize("faces", [1, 80])
def test_keep_carries_the_cache_to_the_next_trace(ico, faces):
    rays = _rays(ico, 800)
    c = db.method("cache", N=8, budget_mb=_budget_mb(8, faces), keep=True, threads=1)
    c.prepare(ico)
    a, b = c.trace(rays), c.trace(rays)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.prim, b.prim)
    assert a.stats["tessellations"] > 0
    if faces == 80:  # everything it needs is still there
        assert b.stats["tessellations"] == 0 and b.stats["peak_bytes"] == a.stats["peak_bytes"]
    assert b.stats["peak_bytes"] <= c.budget_bytes
    with pytest.raises(ValueError, match="keep"):
        db.method("cache", keep=1)


def test_budget_below_one_face_is_refused(ico):
    slot = _cache.face_slot_bytes(16)
    c = db.method("cache", N=16, budget_mb=(slot - 1) / 1e6, threads=1)
    with pytest.raises(ValueError, match=rf"budget_mb: .*below one face.*needs {slot} bytes"):
        c.prepare(ico)
    c = db.method("cache", N=16, budget_fraction=0.5 / ico.num_faces, threads=1)
    with pytest.raises(ValueError, match="budget_fraction: .*below one face"):
        c.prepare(ico)
    c = db.method("cache", N=16, budget_mb=1.5 * slot / 1e6, threads=2)
    with pytest.raises(ValueError, match="fewer than threads=2"):
        c.prepare(ico)


@pytest.mark.parametrize("params", [
    {"budget_mb": 0}, {"budget_mb": -1.0}, {"budget_mb": float("nan")}, {"budget_mb": "5"},
    {"budget_fraction": 0.0}, {"budget_fraction": True}, {"budget_mb": 1.0, "budget_fraction": 0.1},
])
def test_bad_budget_parameters(params):
    name = "budget_mb" if "budget_mb" in params else "budget_fraction"
    with pytest.raises(ValueError, match=name):
        db.method("cache", N=4, **params)


def test_budget_fraction_resolves_from_face_bytes(ico):
    N = 8
    c = db.method("cache", N=N, budget_fraction=0.25, threads=1)
    st = c.prepare(ico)
    slot = _cache.face_slot_bytes(N)
    assert c.budget_bytes == int(0.25 * ico.num_faces * slot)
    assert st.extra["faces_per_thread"] == ico.num_faces // 4
    assert st.extra["arena_bytes"] >= st.extra["faces_per_thread"] * slot
    assert c.config() == {"N": N, "threads": 1, "budget_fraction": 0.25}


def test_shuffled_order_tessellates_more_than_tiles():
    scene = db.scene("icosphere", subdivisions=2)  # 320 faces
    N = 4
    tiles = make_rays("primary", scene, width=64, height=64, order="tiles")
    shuffled = make_rays("primary", scene, width=64, height=64, order="shuffled", order_seed=3)
    c = db.method("cache", N=N, budget_fraction=0.05, threads=1)
    c.prepare(scene)
    a, b = c.trace(tiles), c.trace(shuffled)
    # The same rays in two orders: same hits per ray, many more misses when shuffled.
    ia = np.lexsort(tiles.directions.T)
    ib = np.lexsort(shuffled.directions.T)
    np.testing.assert_array_equal(a.t[ia], b.t[ib])
    assert b.stats["tessellations"] > 3 * a.stats["tessellations"], (a.stats, b.stats)


def test_threads_one_and_two_agree(ico):
    rays = _rays(ico, 4000, seed=8)
    out = []
    for threads in (1, 2):
        c = db.method("cache", N=8, budget_mb=_budget_mb(8, 6), threads=threads)
        c.prepare(ico)
        out.append(c.trace(rays))
    a, b = out
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.prim, b.prim)
    np.testing.assert_array_equal(a.bary, b.bary)
    np.testing.assert_array_equal(a.normal, b.normal)
    assert b.stats["peak_bytes"] <= 6 * _cache.face_slot_bytes(8)


def test_per_face_levels(ico):
    levels = np.random.default_rng(4).integers(1, 9, ico.num_faces)
    rays = _rays(ico, 1000, seed=3)
    d = db.method("direct", N=levels, threads=1)
    d.prepare(ico)
    c = db.method("cache", N=levels, budget_mb=_budget_mb(8, 3), threads=1)
    c.prepare(ico)
    np.testing.assert_array_equal(c.trace(rays).t, d.trace(rays).t)


# -- ray order and the bounce set ---------------------------------------------------------------

def test_tile_order_is_a_permutation_of_8x8_tiles():
    w, h = 20, 11
    idx = tile_order(w, h)
    assert sorted(idx) == list(range(w * h))
    y, x = np.divmod(idx, w)
    tile = (y // 8) * 3 + x // 8
    assert np.all(np.diff(tile) >= 0)  # tiles one after the other, in scanline order
    first = idx[:64]
    assert set(first) == {yy * w + xx for yy in range(8) for xx in range(8)}
    assert list(idx[:3]) == [0, 1, 2] and idx[8] == w  # scanline order inside a tile


def test_orders_permute_the_same_rays():
    scene = db.scene("icosphere")
    given = make_rays("primary", scene, width=24, height=16)
    for order in ("tiles", "shuffled"):
        r = make_rays("primary", scene, width=24, height=16, order=order, order_seed=1)
        assert not np.array_equal(r.directions, given.directions)
        key = lambda rays: rays.directions[np.lexsort(rays.directions.T)]  # noqa: E731
        np.testing.assert_array_equal(key(r), key(given))
    a = make_rays("random", scene, count=100, order="shuffled", order_seed=1)
    b = make_rays("random", scene, count=100, order="shuffled", order_seed=1)
    np.testing.assert_array_equal(a.origins, b.origins)


def test_tiles_needs_pixels_and_orders_are_validated():
    scene = db.scene("icosphere")
    with pytest.raises(ValueError, match="order: 'tiles' needs a camera-based"):
        make_rays("random", scene, count=10, order="tiles")
    with pytest.raises(ValueError,
                       match="order: must be one of given, tiles, shuffled, got 'zigzag'"):
        make_rays("primary", scene, width=4, height=4, order="zigzag")
    rays = make_rays("random", scene, count=10)
    with pytest.raises(ValueError, match="order_seed"):
        reorder(rays, "shuffled", order_seed=1.5)


def test_order_is_in_the_ray_set_cache_key():
    ids = {rayset_id(Named("primary", {"width": 8, "height": 8, "order": o}))
           for o in ("given", "tiles", "shuffled")}
    assert len(ids) == 3


def test_bounce_rays():
    scene = db.scene("icosphere")
    rng = np.random.default_rng(0)
    n = rng.normal(size=(20000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    p = n.copy()
    r = make_rays("bounce", scene, points=p, normals=n, seed=2)
    # Moved off by the shared secondary-ray rule, unbounded, cosine-weighted about the normal.
    o, t0 = spawn(p, n, r.directions, offset_extent(scene))
    np.testing.assert_array_equal(r.origins, o)
    np.testing.assert_array_equal(r.t_min, t0)
    assert np.all(np.isinf(r.t_max)) and np.all(r.t_min == 0)
    cos = np.einsum("ij,ij->i", r.directions, n)
    assert cos.min() >= 0
    assert abs(cos.mean() - 2 / 3) < 0.01   # E[cos] = 2/3 under cosine weighting
    assert abs((cos**2).mean() - 0.5) < 0.01  # E[cos^2] = 1/2
    again = make_rays("bounce", scene, points=p, normals=n, seed=2)
    np.testing.assert_array_equal(again.directions, r.directions)
    # Traced through a method from the icosphere's inside-out sphere: every bounce ray leaves
    # outward from a convex surface and misses it.
    m = db.method("cache", N=8, threads=1)
    m.prepare(scene)
    pts = n * 1.0
    out = m.trace(make_rays("bounce", scene, points=pts, normals=n, offset=1e-3))
    assert out.hit.mean() < 0.01


# -- the table and the plot ---------------------------------------------------------------------

def _cache_runs(path, with_cache: bool = True) -> None:
    """Synthetic runs.csv rows in the results schema (numbers made up, for the table code)."""
    import json

    from dispbench.harness import results

    rows = []
    rs = {"tiles": {"width": 32, "height": 32, "order": "tiles"},
          "shuffled": {"width": 32, "height": 32, "order": "shuffled", "order_seed": 0}}
    for order, p in rs.items():
        base = {"knob": "N", "knob_value": 64, "scene": "icosphere",
                "scene_params": '{"subdivisions":2}', "rayset": "primary",
                "rayset_params": json.dumps(p, sort_keys=True), "n_rays": 1024, "threads": 1,
                "status": "ok", "date": "2026-01-01T00:00:00Z"}
        for m, speed in (("direct", 0.5), ("pretess", 5.0)):
            rows.append({**base, "run_key": f"{m}-{order}", "method": m,
                         "params": '{"N":64,"threads":1}', "mrays_per_s": speed, "stats": "{}"})
        for frac, keep, speed, tess in ((0.01, False, 0.05, 4.0), (1.0, False, 2.0, 0.2),
                                        (0.25, True, 3.8, 0.1), (1.0, True, 4.0, 0.0)):
            params = {"N": 64, "budget_fraction": frac, "threads": 1, **({"keep": True} if keep
                                                                        else {})}
            rows.append({**base, "run_key": f"cache-{order}-{frac}-{keep}", "method": "cache",
                         "params": json.dumps(params),
                         "mrays_per_s": speed if order == "tiles" else speed / 2,
                         "mean_tessellated": tess, "mean_faces": 4.0,
                         "stats": json.dumps({"tessellations": int(tess * 1024),
                                              "evictions": 100, "peak_bytes": 300000,
                                              "tess_share": 0.5, "tess_ns_per_tri": 80.0})})
    results.write_rows(path, [r for r in rows if with_cache or r["method"] != "cache"])


def test_cache_table_and_plot(tmp_path):
    from dispbench.harness.figures import FIGURES
    from dispbench.harness.figures.common import FigureContext, ResultsMissing
    from dispbench.harness.tables import load_frame
    from dispbench.harness.tables_cache import cache_table

    res = tmp_path / "results"
    res.mkdir()
    ctx = FigureContext(results_dir=res, out_dir=tmp_path / "fig", formats=("png",), dpi=40,
                        progress=False)
    _cache_runs(res / "runs.csv", with_cache=False)
    assert "No `cache` rows yet" in cache_table(load_frame(res))
    with pytest.raises(ResultsMissing, match="cache"):
        FIGURES["plot_cache"](ctx)
    _cache_runs(res / "runs.csv")
    text = cache_table(load_frame(res))
    assert "## icosphere(subdivisions=2), N = 64, primary 32x32, 1 thread(s)" in text
    # budget 1 %, tiles: hit rate 1 - 4 / 4 = 0; 4,000 tessellations per 1,000 rays; 0.1 x direct.
    assert "| 1 % | cold | tiles | 0.0000 | 4000.0 | 97.7 | 0.050 | 0.10 | 300000 | 0.50 |" in text
    assert "| 100 % | cold | shuffled | 0.9500 | 200.0 |" in text
    # x pretess 0.05 / 5 = 0.01, x warm 100 % (kept, tiles: 4.0) 0.05 / 4 = 0.01, 80 ns/tri.
    assert "| 0.50 | 0.01 | 0.01 | 80 |" in text
    assert "| 25 % | kept | tiles | 0.9750 | 100.0 | 97.7 | 3.800 | 7.60 | 300000 | 0.50 | " \
           "0.76 | 0.95 | 80 |" in text
    # The anchor: the kept 100 % cache against pretess on the same rays (4.0 / 5.0).
    anchor = text.split("## Anchor: the warm cache holding every face against pretess")[1]
    assert "| icosphere(subdivisions=2) | 64 | primary 32x32 | tiles | 1 | 5.000 | 0.500 | " \
           "4.000 | 0.80 |" in anchor
    assert "25 % kept, tiles = 0.95 x the warm unlimited cache" in anchor
    below = text.split("## Where the cache falls below direct")[1]
    assert "budget 1 %" in below and "budget 100 %" not in below
    paths = FIGURES["plot_cache"](ctx)
    assert paths and paths[0].exists() and paths[0].stat().st_size > 1000


def test_bounce_from_tiled_reference_hits(tmp_path):
    # The runner's path: bounce rays start at the reference's primary hits, in their order.
    from dispbench.harness import references

    scene = db.scene("icosphere")
    prim = {"width": 16, "height": 16, "order": "tiles"}
    ref_cfg = {"method": "direct", "N": 8}
    base = references.ensure(scene, Named("primary", prim), ref_cfg, tmp_path)
    b = references.ensure(scene, Named("bounce", {"primary": prim, "seed": 1, "offset": 1e-3}),
                          ref_cfg, tmp_path)
    hit = base.hit
    assert len(b.rays) == hit.sum() > 0
    p = base.rays.origins[hit] + base.t[hit, None] * base.rays.directions[hit]
    np.testing.assert_allclose(b.rays.origins, p + 1e-3 * scene.size * base.normal[hit])
    # Tiles order carried through: the first 64 primary rays are the first tile's pixels.
    np.testing.assert_array_equal(base.rays.directions,
                                  make_rays("primary", scene, **prim).directions)


def test_direct_on_rays_through_grid_points(ico):
    """Rays aimed exactly at level-N grid points (interior and edge points alike): direct once
    missed the near hit of about 10 % of them (its walk skipped the fan cell whose watertight
    test takes the shared point), now it searches a corner's fan where the line meets its
    ruling (direct.hpp, Walker::test_cell)."""
    N = 4
    tris, _, _ = micro_mesh(ico, N)
    pts = tris.reshape(-1, 3)[::3]
    rng = np.random.default_rng(2)
    o = pts * 3.0 + rng.normal(size=pts.shape) * 0.2
    rays = db.Rays.make(o, pts - o)
    t, _ = brute_force(tris, rays.origins, rays.directions)
    np.testing.assert_allclose(t, 1.0, atol=1e-9)  # the truth: each ray's aimed point
    d = db.method("direct", N=N, threads=1)
    d.prepare(ico)
    np.testing.assert_allclose(d.trace(rays).t, t, rtol=1e-9)


@pytest.mark.parametrize("method", ["cache", "direct", "hier", "hierstore"])
@pytest.mark.parametrize("N", [1, 3])
def test_flat_sheet_edges_on_coordinate_planes(method, N):
    """A flat sheet in z = 0 with no displacement, rays aimed exactly at its interior edges on
    x = 0 and y = 0: every micro-triangle box there is flat and has a face at 0, where float
    rounding alone leaves no margin. cache's face BVH culled such a ray from both faces (2 %
    of these rays missed) until its boxes were padded (face_bvh.hpp, set_face_box)."""
    v, f, nrm = square_grid(2)
    sc = db.Scene(v - [0.5, 0.5, 0.0], f, nrm, displacement={"type": "constant", "value": 0.0})
    rng = np.random.default_rng(5)
    k = 4000
    t = np.column_stack([rng.uniform(-0.45, 0.45, (k, 2)), np.zeros(k)])
    t[: k // 2, 0] = 0.0
    t[k // 2:, 1] = 0.0
    o = t + np.column_stack([rng.normal(size=(k, 2)) * 2, rng.uniform(1, 5, k)])
    m = db.method(method, N=N, threads=1)
    m.prepare(sc)
    h = m.trace(o, t - o)
    assert h.hit.all(), f"{(~h.hit).sum()} of {k} rays missed"
    np.testing.assert_allclose(h.t, 1.0, atol=1e-9)


def _assert_same_hits(a: db.Hits, b: db.Hits) -> None:
    np.testing.assert_array_equal(a.prim, b.prim)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.bary, b.bary)
    np.testing.assert_array_equal(a.normal, b.normal)


@pytest.mark.parametrize("N", [1, 3, 8])
def test_rays_parallel_to_slabs_and_box_faces(N):
    """The vector tests of the warm kernel (cache.hpp's four-lane face slabs, its two-lane shell
    BVH test, face_bvh.hpp's four-lane node test and branch-free edge-sign cull) against
    direct, bitwise, where their lane rules matter: a flat displaced sheet, rays with
    d_z = 0 exactly (parallel to its base-normal slab, b == 0: each face decides that slab
    alone) at z on the sheet, on its box faces and just off them, rays with d_x or d_y = 0
    (parallel to the in-plane slabs of the axis-aligned edges, and to box faces), and rays
    aimed at grid points and box corners."""
    v, f, nrm = square_grid(3)
    h0 = 0.05
    sc = db.Scene(v - [0.5, 0.5, 0.0], f, nrm, displacement={"type": "constant", "value": h0})
    rng = np.random.default_rng(11)
    k = 1500
    grid = np.linspace(-0.5, 0.5, 3 * N + 1)
    # On the plane z = h0 (the sheet), on z = 0 (its base) and just off either, along x/y.
    z = rng.choice([h0, 0.0, np.nextafter(h0, 1), np.nextafter(h0, 0), h0 * 0.5], k)
    o1 = np.column_stack([rng.uniform(-2, 2, k), rng.choice(grid, k), z])
    d1 = np.column_stack([rng.normal(size=k), rng.normal(size=k), np.zeros(k)])
    d1[: k // 3, 1] = 0.0  # also parallel to the x-edges' slabs and the boxes' y faces
    # Axis-parallel rays down onto grid points and through box corners and edges.
    t = np.column_stack([rng.choice(grid, k), rng.choice(grid, k), np.full(k, h0)])
    o2 = t + [0.0, 0.0, 1.0]
    d2 = np.tile([0.0, 0.0, -1.0], (k, 1))
    o3 = t + np.column_stack([rng.normal(size=(k, 2)), rng.uniform(0.5, 2, k)])
    d3 = t - o3
    o3[: k // 2, 0] = t[: k // 2, 0]  # in the plane x = grid line: d_x = 0
    d3[: k // 2, 0] = 0.0
    rays = db.Rays.make(np.vstack([o1, o2, o3]), np.vstack([d1, d2, d3]))
    ref = db.method("direct", N=N, threads=1)
    ref.prepare(sc)
    want = ref.trace(rays)
    c = db.method("cache", N=N, budget_mb=_budget_mb(N, 4), threads=1)
    c.prepare(sc)
    got = c.trace(rays)
    assert 0.3 < want.hit.mean() < 1.0
    # Rays through grid points and along grid lines meet several micro-triangles of a face at
    # the same t: both methods take the first they test (direct in its walk's order, cache in
    # its BVH's), so t and face are bitwise equal and bary and normal may be another
    # micro-triangle's rounding of the same point (1e-16 here; the previous kernel gave the
    # same bits as this one on these rays, checked with its build).
    np.testing.assert_array_equal(got.prim, want.prim)
    np.testing.assert_array_equal(got.t, want.t)
    np.testing.assert_allclose(got.bary, want.bary, rtol=0, atol=1e-15)
    np.testing.assert_allclose(got.normal, want.normal, rtol=0, atol=1e-15)


@pytest.mark.parametrize("radius", [1e-99, 1e-12, 1e12, 1e98])
def test_far_scales_equal_direct(radius):
    """Scenes far from unit size (the scene checks take extents of 1e-100 .. 1e100 and
    cameras within 1e100), traced by the warm cache (kept over two traces) and by direct:
    bitwise equal."""
    sc = db.scene("icosphere", subdivisions=1, radius=radius)
    rays = db.rays("random", sc, count=1500)
    ref = db.method("direct", N=5, threads=1)
    ref.prepare(sc)
    want = ref.trace(rays)
    c = db.method("cache", N=5, budget_mb=_budget_mb(5, 80), keep=True, threads=1)
    c.prepare(sc)
    c.trace(rays)
    got = c.trace(rays)
    assert got.stats["tessellations"] == 0  # warm: every face it needs is cached
    assert want.hit.mean() > 0.5
    _assert_same_hits(got, want)
