"""Per-face displacement bounds: conservative for every type (dense sampling), tight where
proven (thickness over sampled range), valid for the level-N micro-triangles in shell
coordinates on twisted normals, the sphere's definition in both branches, and the evaluators'
heights bitwise unchanged."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from eval_cases import cases, points, sphere_hits

from dispbench.datasets import Scene, grid_barycentrics
from dispbench.datasets import _displacement as D

from brute import sphere_h
from meshes import level_cells, square_grid, tilted_icosphere, twisted_sphere_arrays


def _plane(cells: int = 5):
    v, f, n = square_grid(cells)
    return v, f, n, 1.9 * v[:, :2] - 0.27


def _bounds(sc: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lo, hi, proven = D.face_bounds(sc.core, threads=1, with_proven=True)
    return np.asarray(lo), np.asarray(hi), np.asarray(proven).astype(bool)


def _dense(sc: Scene, level: int = 24, random: int = 600, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    b = np.concatenate([grid_barycentrics(level), rng.dirichlet([1, 1, 1], random),
                        rng.dirichlet([0.15, 0.15, 0.15], random)])
    F = sc.num_faces
    fid = np.repeat(np.arange(F, dtype=np.int32), len(b))
    return sc.heights(fid, np.tile(b, (F, 1))).reshape(F, len(b))


IMG = np.random.default_rng(4).uniform(-1.0, 1.0, (9, 7))
IMG[3, :] = 4.0  # a one-texel ridge

SPECS = {
    "constant": {"type": "constant", "value": -0.031},
    "sphere": {"type": "sphere", "radius": 1.15, "center": [0.1, -0.05, 0.08]},
    "sphere-misses": {"type": "sphere", "radius": 0.4, "center": [0.9, 0.2, 0.1]},
    "noise": {"type": "noise", "amplitude": 0.15, "frequency": 2.0, "octaves": 4, "seed": 2},
    "turbulence": {"type": "noise", "amplitude": -0.1, "frequency": 3.0, "octaves": 3,
                   "turbulence": True, "seed": 5},
    "smooth": {"type": "smooth"},
    "sum": {"type": "sum", "terms": [
        {"type": "smooth"}, {"type": "scale", "factor": -0.5, "of": {
            "type": "sphere", "radius": 1.2, "center": [0.0, 0.1, 0.0]}},
        {"type": "noise", "amplitude": 0.02, "frequency": 4.0, "octaves": 2}]},
}


@pytest.mark.parametrize("name", sorted(SPECS))
def test_bounds_contain_dense_samples_on_twisted_normals(name: str) -> None:
    v, f, n = twisted_sphere_arrays()
    sc = Scene(v, f, n, displacement=SPECS[name])
    lo, hi, proven = _bounds(sc)
    h = _dense(sc)
    tol = 1e-13 * max(1.0, np.abs(h).max())
    assert (h >= lo[:, None] - tol).all(), float((h - lo[:, None]).min())
    assert (h <= hi[:, None] + tol).all(), float((h - hi[:, None]).max())
    # Proven everywhere, except that programs with smooth may fall back to the sampled
    # estimate on faces whose enclosures did not converge within the budget (on this mesh:
    # all faces of smooth alone, 35 % of the sum's); the dense check above covers those too.
    if "smooth" not in str(SPECS[name]):
        assert proven.all()
    if name == "constant":
        assert (lo == -0.031).all() and (hi == -0.031).all()  # exact


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_texture_bounds_contain_dense_samples_and_are_exact_per_cell(wrap: str) -> None:
    v, f, n, uv = _plane()
    sc = Scene(v, f, n, uv=uv, displacement={"type": "texture", "image": IMG,
                                             "amplitude": 0.05, "scale": [1.0, 1.3],
                                             "wrap": wrap})
    lo, hi, proven = _bounds(sc)
    h = _dense(sc, level=96)
    assert (h >= lo[:, None] - 1e-15).all() and (h <= hi[:, None] + 1e-15).all()
    assert proven.all()
    # Exact per texel cell, refined to 0.5 % of the range each side; the level-96 samples
    # themselves miss some peaks at texel centres, so the ratio to them can exceed 1.01.
    rng_ = h.max(1) - h.min(1)
    flat = rng_ == 0
    assert (hi[flat] - lo[flat] <= 1e-14).all()
    ratio = (hi - lo)[~flat] / rng_[~flat]
    assert ratio.mean() < 1.02 and ratio.max() < 1.1, (ratio.mean(), ratio.max())


@pytest.mark.parametrize("scene_fn", ["icosphere", "tilted"])
def test_sphere_bounds_are_tight(scene_fn: str) -> None:
    if scene_fn == "icosphere":
        import dispbench as db
        sc = db.scene("icosphere")
    else:
        sc = tilted_icosphere()
    lo, hi, _ = _bounds(sc)
    h = _dense(sc, level=64)
    ratio = (hi - lo) / (h.max(1) - h.min(1))
    assert (h >= lo[:, None] - 1e-13).all() and (h <= hi[:, None] + 1e-13).all()
    assert ratio.max() <= 1.02, ratio.max()


# -- sphere definition --------------------------------------------------------------------

def test_sphere_closest_approach_where_the_normal_line_misses() -> None:
    """A triangle at z = 2 with normals +z over the unit sphere: the normal line misses the
    sphere outside the unit disc, where h is the closest approach -n.d/|n|^2 = -2; inside it
    is the far root sqrt(1 - r^2) - 2; the two agree on the circle (continuous)."""
    v = np.array([[-2.0, -2.0, 2.0], [2.0, -2.0, 2.0], [0.0, 2.5, 2.0]])
    n = np.tile([0.0, 0.0, 1.0], (3, 1))
    sc = Scene(v, [[0, 1, 2]], n, displacement={"type": "sphere", "radius": 1.0})
    rng = np.random.default_rng(0)
    b = np.concatenate([rng.dirichlet([1, 1, 1], 4000), grid_barycentrics(40)])
    h = sc.heights(np.zeros(len(b), np.int32), b)
    P = b @ v
    r2 = (P[:, :2] ** 2).sum(1)
    expect = np.where(r2 >= 1.0, -2.0, np.sqrt(np.maximum(1.0 - r2, 0.0)) - 2.0)
    assert (r2 > 1).sum() > 100 and (r2 < 1).sum() > 100  # both branches exercised
    np.testing.assert_allclose(h, expect, rtol=0, atol=1e-12)
    lo, hi, proven = _bounds(sc)
    assert proven.all()
    assert lo[0] <= -2.0 and lo[0] > -2.0 - 1e-9 and hi[0] >= -1.0 and hi[0] < -1.0 + 0.01


def test_sphere_matches_numpy_formula_in_both_branches() -> None:
    """Random twisted mesh and a small off-centre sphere: many normal lines miss it."""
    v, f, n = twisted_sphere_arrays(seed=6)
    spec = SPECS["sphere-misses"]
    sc = Scene(v, f, n, displacement=spec)
    fid, b = points(sc, seed=2)
    P = np.einsum("ij,ijk->ik", b, v[f[fid]])
    nn = np.einsum("ij,ijk->ik", b, n[f[fid]])
    ref = sphere_h(P, nn, spec["radius"], spec["center"])  # (-nd + sqrt(max(disc, 0))) / nn
    d = P - np.asarray(spec["center"])
    disc = (nn * d).sum(1) ** 2 - (nn * nn).sum(1) * ((d * d).sum(1) - spec["radius"] ** 2)
    assert (disc < 0).sum() > 100 and (disc > 0).sum() > 100
    np.testing.assert_allclose(sc.heights(fid, b), ref, rtol=0, atol=1e-12)


def _torus(major: float = 1.0, minor: float = 0.35, around: int = 16, tube: int = 8):
    phi = 2 * np.pi * np.arange(around) / around
    th = 2 * np.pi * np.arange(tube) / tube
    P, Th = np.meshgrid(phi, th, indexing="ij")
    rad = major + minor * np.cos(Th)
    v = np.stack([rad * np.cos(P), rad * np.sin(P), minor * np.sin(Th)], -1).reshape(-1, 3)
    n = np.stack([np.cos(Th) * np.cos(P), np.cos(Th) * np.sin(P), np.sin(Th)], -1).reshape(-1, 3)
    idx = np.arange(around * tube).reshape(around, tube)
    a, b = idx, np.roll(idx, -1, 0)
    c, d = np.roll(b, -1, 1), np.roll(idx, -1, 1)
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, d], -1).reshape(-1, 3)])
    return v, f, n


def test_torus_face_bounds_are_sane() -> None:
    """Issue 9's torus (scaled off-centre sphere, analytic normals): the inner faces' normal
    lines miss the sphere; bounds once blew up to [-9580, 4791]."""
    v, f, n = _torus()
    spec = {"type": "scale", "factor": 0.1,
            "of": {"type": "sphere", "radius": 1.5, "center": [0.2, 0.1, 0.0]}}
    sc = Scene(v, f, n, displacement=spec)
    lo, hi, proven = _bounds(sc)
    h = _dense(sc, level=32)
    assert proven.all()
    assert (h >= lo[:, None] - 1e-13).all() and (h <= hi[:, None] + 1e-13).all()
    assert np.abs(np.concatenate([lo, hi])).max() < 0.3  # |h| <= 0.1 (R + |c| + |P|)
    ratio = (hi - lo) / np.maximum(h.max(1) - h.min(1), 1e-300)
    assert np.median(ratio) < 1.02 and ratio.max() < 1.1, (np.median(ratio), ratio.max())


# -- micro-triangles in shell coordinates ------------------------------------------------------

def _grid_cells(N: int) -> np.ndarray:
    """(N^2, 3, 3): each level-N cell's three corner barycentrics (lower and upper cells)."""
    return level_cells(N) / N


def _shell_heights(p: np.ndarray, nrm: np.ndarray, X: np.ndarray) -> list[np.ndarray]:
    """All real h with X on the plane of the level triangle (p_q + h n_q): the roots of the
    cubic det(e1(h), e2(h), X - p0 - h n0) (as in march.hpp), by companion eigenvalues."""
    E1, E2 = p[1] - p[0], p[2] - p[0]
    D1, D2 = nrm[1] - nrm[0], nrm[2] - nrm[0]
    C0, C1, C2 = np.cross(E1, E2), np.cross(E1, D2) + np.cross(D1, E2), np.cross(D1, D2)
    W = X - p[0]
    k0, k1 = W @ C0, W @ C1 - C0 @ nrm[0]
    k2, k3 = W @ C2 - C1 @ nrm[0], -(C2 @ nrm[0])
    out = []
    for a0, a1, a2 in zip(k0, k1, k2, strict=True):
        coeffs = [k3, a2, a1, a0]
        lead = next(i for i, c in enumerate(coeffs) if abs(c) > 1e-14 * max(map(abs, coeffs)))
        r = np.roots(coeffs[lead:])
        out.append(r[np.abs(r.imag) < 1e-9].real)
    return out


def _transversal(p: np.ndarray, nrm: np.ndarray, lo: float, hi: float) -> bool:
    """u(h).n_q > 0 for every h in [lo, hi] and every vertex normal (sampled finely)."""
    E1, E2 = p[1] - p[0], p[2] - p[0]
    D1, D2 = nrm[1] - nrm[0], nrm[2] - nrm[0]
    for h in np.linspace(lo, hi, 201):
        m = np.cross(E1 + h * D1, E2 + h * D2)
        if not (nrm @ m > 0).all():
            return False
    return True


MICRO_SPECS = {
    "sphere": {"type": "sphere", "radius": 1.25, "center": [0.15, -0.1, 0.05]},
    "smooth+noise": {"type": "sum", "terms": [
        {"type": "smooth"},
        {"type": "noise", "amplitude": 0.06, "frequency": 3.0, "octaves": 2, "seed": 1}]},
}


@functools.cache
def _micro_scene(name: str) -> tuple:
    """(v, f, normals, scene, h_lo, h_hi) of a MICRO_SPECS case, built once for every N (a
    smooth program's tight bounds take about a second; the scene's arrays are read-only)."""
    v, f, nv = twisted_sphere_arrays(subdivisions=0, seed=11)
    sc = Scene(v, f, nv, displacement=MICRO_SPECS[name])
    lo, hi, _ = _bounds(sc)
    for a in (v, f, nv, lo, hi):
        a.setflags(write=False)
    return v, f, nv, sc, lo, hi


@pytest.mark.parametrize("name", sorted(MICRO_SPECS))
@pytest.mark.parametrize("N", [1, 2, 3, 5])
def test_micro_triangle_points_lie_in_the_face_bounds(name: str, N: int) -> None:
    """Points of every level-N micro-triangle (normals tilted up to 25 degrees), written in the
    face's shell coordinates, have their height in [min h_i, max h_i] of the triangle's corners
    (the argument in displacement.hpp), hence in the face's [h_lo, h_hi], with zero margin."""
    v, f, nv, sc, lo, hi = _micro_scene(name)
    cells = _grid_cells(N)
    rng = np.random.default_rng(N)
    lam = np.concatenate([rng.dirichlet([1, 1, 1], 24), np.eye(3), [[1 / 3] * 3]])
    worst = 0.0
    for face in range(sc.num_faces):
        p, nrm = v[f[face]], nv[f[face]]
        span = hi[face] - lo[face]
        assert _transversal(p, nrm, lo[face], hi[face])  # the argument's one condition
        g = cells.reshape(-1, 3)
        hs = sc.heights(np.full(len(g), face, np.int32), g).reshape(-1, 3)
        S = (g @ p + hs.reshape(-1)[:, None] * (g @ nrm)).reshape(-1, 3, 3)
        X = np.einsum("lk,ckd->cld", lam, S).reshape(-1, 3)  # points of every micro-triangle
        hmin = np.repeat(hs.min(1), len(lam))
        hmax = np.repeat(hs.max(1), len(lam))
        roots = _shell_heights(p, nrm, X)
        tol = 1e-9 * (span + 1e-3)
        for r, a, b in zip(roots, hmin, hmax, strict=True):
            # the roots in the shell (other roots of the cubic are other sheets, far away)
            near = r[(r >= lo[face] - tol) & (r <= hi[face] + tol)]
            assert near.size >= 1
            # every shell height near the shell lies in the corners' range
            out = np.maximum(a - near, near - b).max()
            worst = max(worst, out)
            assert out <= tol, (face, near, a, b)
            assert near.min() >= lo[face] - tol and near.max() <= hi[face] + tol
    assert worst <= 1e-9


def test_twisted_normals_do_push_corner_interpolation_out_of_range() -> None:
    """The reason the check above needs shell coordinates: at the micro-triangle's own
    barycentrics, P(lambda) + h n(lambda) misses the micro-triangle point by the second-order
    term sum lambda_i (h_i - hbar)(n_i - nbar), which is not small on these meshes."""
    v, f, nv = twisted_sphere_arrays(subdivisions=0, seed=11)
    sc = Scene(v, f, nv, displacement=MICRO_SPECS["sphere"])
    g = _grid_cells(1).reshape(-1, 3)
    worst = 0.0
    for face in range(sc.num_faces):
        p, nrm = v[f[face]], nv[f[face]]
        h = sc.heights(np.full(3, face, np.int32), g)
        lam = np.array([1 / 3] * 3)
        X = lam @ (p + h[:, None] * nrm)
        hbar = lam @ h
        worst = max(worst, float(np.linalg.norm(X - (lam @ p + hbar * (lam @ nrm)))))
    assert worst > 1e-3


# -- evaluators bitwise ---------------------------------------------------------------------

def test_evaluators_bitwise_unchanged() -> None:
    """Heights of a fixed set of evaluations equal, bit for bit, those saved from main's build
    (commit fcf3476) in tests/data/eval_golden.npz (see tests/eval_cases.py)."""
    import pathlib
    gold = np.load(pathlib.Path(__file__).parent / "data" / "eval_golden.npz")
    for name, sc in cases().items():
        fid, b = points(sc)
        h = sc.heights(fid, b)
        ref = gold[name]
        if name == "sphere":
            keep = sphere_hits(sc, fid, b)
            assert np.isnan(ref[~keep]).all()
            h, ref = h[keep], ref[keep]
        assert h.tobytes() == ref.tobytes(), name
