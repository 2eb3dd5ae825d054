"""The displacement types noise, texture and smooth: conservative bounds, smoothing's edge
properties, noise determinism, and spec errors that name the field."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from dispbench.datasets import Scene, grid_barycentrics
from dispbench.datasets import _displacement as D
from dispbench.datasets.displacement import _splitmix64, noise_permutation

from meshes import square_grid


def _sphere_mesh(subdivisions: int = 2, tilt: float = 0.0, seed: int = 0, scale_n: bool = False):
    """Icosphere with unit radial normals, optionally tilted and rescaled per vertex."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(m.vertices, np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    n = v.copy()
    rng = np.random.default_rng(seed)
    if tilt:
        n = n + tilt * rng.normal(size=n.shape)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
    if scale_n:
        n *= rng.uniform(0.7, 1.3, size=(len(n), 1))
    return v, np.asarray(m.faces), n


def _plane_mesh(cells: int = 12, tiles: float = 1.7):
    """A flat square grid in z = 0 with +z normals and uv = tiles * (x, y) (non-integer tiling)."""
    v, f, n = square_grid(cells)
    return v, f, n, tiles * v[:, :2] - 0.31  # offset: negative uv exercises the wrap


def _raw_bounds(sc: Scene) -> tuple[np.ndarray, np.ndarray]:
    """The evaluators' per-face bounds before the Scene pads them: the ones its constructor
    computed (computing them again doubled these tests' time; that they do not depend on the
    thread count is test_bounds_do_not_depend_on_the_thread_count's)."""
    lo, hi = sc._computed
    return lo.copy(), hi.copy()


def test_bounds_do_not_depend_on_the_thread_count() -> None:
    v, f, n = _sphere_mesh(1, tilt=0.3, scale_n=True)
    sc = Scene(v, f, n, displacement=SPHERE_SPECS["smooth+noise"])
    for threads in (1, 3):
        lo, hi = D.face_bounds(sc.core, threads=threads)
        np.testing.assert_array_equal(np.asarray(lo), sc._computed[0])
        np.testing.assert_array_equal(np.asarray(hi), sc._computed[1])


def _dense_heights(sc: Scene, per_face: int = 400, seed: int = 1) -> np.ndarray:
    """Heights at random interior points plus the level-16 grid (edges and vertices) per face."""
    F = sc.num_faces
    rng = np.random.default_rng(seed)
    b = np.concatenate([rng.dirichlet([1.0, 1.0, 1.0], size=per_face),
                        rng.dirichlet([0.2, 0.2, 0.2], size=per_face),  # near the corners/edges
                        grid_barycentrics(16)])
    fid = np.repeat(np.arange(F, dtype=np.int32), len(b))
    return sc.heights(fid, np.tile(b, (F, 1))).reshape(F, len(b))


def _texture_image(seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = rng.uniform(-1.0, 1.0, size=(9, 13))
    img[4, :] = 5.0  # a thin ridge, one texel wide
    return img


SPHERE_SPECS = {
    "noise-fbm": {"type": "noise", "amplitude": 0.2, "frequency": 2.5, "octaves": 5, "seed": 7},
    "noise-low-frequency": {"type": "noise", "amplitude": 0.3, "frequency": 0.05, "octaves": 3},
    "noise-turbulence": {"type": "noise", "amplitude": -0.1, "frequency": 4.0, "octaves": 4,
                         "turbulence": True, "gain": 0.6, "lacunarity": 2.3},
    "noise-turbulence-low-frequency": {"type": "noise", "amplitude": 0.3, "frequency": 0.4,
                                       "octaves": 6, "turbulence": True},
    "smooth": {"type": "smooth"},
    "smooth+noise": {"type": "sum", "terms": [
        {"type": "smooth"},
        {"type": "scale", "factor": -2.0, "of": {"type": "noise", "amplitude": 0.05,
                                                  "frequency": 6.0, "octaves": 2}}]},
}


@pytest.mark.parametrize("name", sorted(SPHERE_SPECS))
@pytest.mark.parametrize("tilt", [0.0, 0.3])
def test_bounds_conservative_on_sphere_mesh(name: str, tilt: float) -> None:
    v, f, n = _sphere_mesh(2, tilt=tilt, scale_n=tilt > 0)
    sc = Scene(v, f, n, displacement=SPHERE_SPECS[name])
    lo, hi = _raw_bounds(sc)
    h = _dense_heights(sc)
    tol = 1e-12  # rounding of the interpolated points; heights here are O(0.1)
    assert (h >= lo[:, None] - tol).all(), (h - lo[:, None]).min()
    assert (h <= hi[:, None] + tol).all(), (h - hi[:, None]).max()
    assert (hi - lo).max() > 0


def test_low_frequency_noise_bound_is_per_face() -> None:
    """The Lipschitz refinement makes slowly varying noise's bounds far tighter than +-1.5 amp."""
    v, f, n = _sphere_mesh(2)
    sc = Scene(v, f, n, displacement=SPHERE_SPECS["noise-low-frequency"])
    lo, hi = _raw_bounds(sc)
    global_width = 2 * 1.5 * 0.3 * (1 + 0.5 + 0.25)
    assert (hi - lo).max() < 0.2 * global_width


@pytest.mark.parametrize("turbulence", [False, True])
def test_noise_bounds_conservative_at_terrain_scale(turbulence: bool) -> None:
    """The terrain's regime: 30 m cells, octaves from 2.4 km down to 5 m wavelength, where the
    joint (multi-octave) sample bound is used."""
    from dispbench.datasets.scenes.terrain import grid_mesh

    v, f = grid_mesh(6, 30.0)
    v = v + np.array([1234.0, 987.0, 0.0])
    n = np.tile([0.0, 0.0, 1.0], (len(v), 1))
    spec = {"type": "noise", "amplitude": 220.0, "frequency": 1 / 2400, "octaves": 10,
            "seed": 5, "turbulence": turbulence}
    sc = Scene(v, f, n, displacement=spec)
    lo, hi = _raw_bounds(sc)
    h = _dense_heights(sc, per_face=1500)
    assert (h >= lo[:, None] - 1e-9).all() and (h <= hi[:, None] + 1e-9).all()
    # and far tighter than the per-octave global bound (1.5 x 220 x ~2 m)
    assert (hi - lo).max() < 0.1 * 1.5 * 220 * 2


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_texture_bounds_conservative_and_eval_matches_numpy(wrap: str) -> None:
    v, f, n, uv = _plane_mesh()
    img = _texture_image()
    spec = {"type": "texture", "image": img, "amplitude": 0.05, "offset": 0.01,
            "scale": [1.0, 1.3], "wrap": wrap}
    sc = Scene(v, f, n, displacement=spec, uv=uv)
    lo, hi = _raw_bounds(sc)
    h = _dense_heights(sc)
    assert (h >= lo[:, None] - 1e-12).all() and (h <= hi[:, None] + 1e-12).all()
    # The ridge row is inside some faces' footprints and outside others': bounds are per face.
    assert hi.max() == pytest.approx(0.01 + 0.05 * 5.0) and hi.min() < 0.01 + 0.05 * 2.0

    # Independent numpy bilinear filter with texel centres at (c + 0.5) / W.
    rng = np.random.default_rng(5)
    F = sc.num_faces
    fid = rng.integers(0, F, 500).astype(np.int32)
    b = rng.dirichlet([1.0, 1.0, 1.0], size=500)
    uvp = np.einsum("ij,ijk->ik", b, uv[f[fid]]) * np.array([1.0, 1.3])
    H, W = img.shape
    x, y = uvp[:, 0] * W - 0.5, uvp[:, 1] * H - 0.5
    c0, r0 = np.floor(x).astype(int), np.floor(y).astype(int)
    tx, ty = x - c0, y - r0

    def tex(r, c):
        if wrap == "repeat":
            return img[r % H, c % W]
        return img[np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)]

    ref = ((1 - ty) * ((1 - tx) * tex(r0, c0) + tx * tex(r0, c0 + 1))
           + ty * ((1 - tx) * tex(r0 + 1, c0) + tx * tex(r0 + 1, c0 + 1)))
    np.testing.assert_allclose(sc.heights(fid, b), 0.01 + 0.05 * ref, rtol=0, atol=1e-13)


# -- smoothing ------------------------------------------------------------------------------

def _edge_pairs(f: np.ndarray) -> list[tuple[int, int, int, int]]:
    """(face1, face2, vertex a, vertex b) for every edge shared by two faces."""
    seen: dict[tuple[int, int], int] = {}
    out = []
    for fi, tri in enumerate(f):
        for c in range(3):
            a, b = int(tri[c]), int(tri[(c + 1) % 3])
            key = (min(a, b), max(a, b))
            if key in seen:
                out.append((seen[key], fi, *key))
            else:
                seen[key] = fi
    return out


def _bary_of(tri: np.ndarray, weights: dict[int, float]) -> np.ndarray:
    return np.array([weights.get(int(x), 0.0) for x in tri])


def _surface(sc: Scene, fid: np.ndarray, b: np.ndarray) -> np.ndarray:
    tri = sc.faces[fid]
    P = np.einsum("ij,ijk->ik", b, sc.vertices[tri])
    n = np.einsum("ij,ijk->ik", b, sc.normals[tri])
    return P + sc.heights(fid.astype(np.int32), b)[:, None] * n


@pytest.fixture(scope="module")
def smooth_scene() -> Scene:
    # Tilted, non-unit normals: the construction must not rely on radial or unit normals.
    v, f, n = _sphere_mesh(1, tilt=0.25, seed=4, scale_n=True)
    return Scene(v, f, n, displacement={"type": "smooth"})


def test_smooth_zero_at_vertices(smooth_scene: Scene) -> None:
    F = smooth_scene.num_faces
    fid = np.repeat(np.arange(F, dtype=np.int32), 3)
    h = smooth_scene.heights(fid, np.tile(np.eye(3), (F, 1)))
    assert np.abs(h).max() == 0.0  # exactly: every term carries a zero weight factor
    assert np.abs(_dense_heights(smooth_scene)).max() > 1e-3  # and it does displace


def test_smooth_same_points_across_shared_edges(smooth_scene: Scene) -> None:
    sc = smooth_scene
    pairs = _edge_pairs(sc.faces)
    ts = np.linspace(0.0, 1.0, 17)
    f1, f2, b1, b2 = [], [], [], []
    for fa, fb, a, b in pairs:
        for t in ts:
            w = {a: 1.0 - t, b: t}
            f1.append(fa), f2.append(fb)
            b1.append(_bary_of(sc.faces[fa], w)), b2.append(_bary_of(sc.faces[fb], w))
    f1, f2 = np.array(f1, np.int32), np.array(f2, np.int32)
    b1, b2 = np.array(b1), np.array(b2)
    h1, h2 = sc.heights(f1, b1), sc.heights(f2, b2)
    # The edge curve is evaluated in mesh-index order on both sides, so the heights agree to
    # rounding of the blend (one or two ulps of h).
    assert np.abs(h1 - h2).max() < 1e-14
    S1, S2 = _surface(sc, f1, b1), _surface(sc, f2, b2)
    assert np.abs(S1 - S2).max() < 1e-12


def _fd_normal(sc: Scene, fid: int, tri: np.ndarray, a: int, b: int, t: float,
               eps: float) -> np.ndarray:
    """Unit normal of the limit surface of face ``fid`` at edge point (a, b, t), by one-sided
    differences into the face, oriented like the interpolated vertex normal."""
    third = int([x for x in tri if x not in (a, b)][0])
    e0 = _bary_of(tri, {a: 1.0 - t, b: t})
    ep = _bary_of(tri, {a: 1.0 - t - eps, b: t + eps})
    em = _bary_of(tri, {a: 1.0 - t + eps, b: t - eps})
    ei = (1 - eps) * e0 + eps * _bary_of(tri, {third: 1.0})
    S = _surface(sc, np.full(4, fid), np.stack([e0, ep, em, ei]))
    nrm = np.cross(S[1] - S[2], S[3] - S[0])
    nrm /= np.linalg.norm(nrm)
    ninterp = e0 @ sc.normals[tri]
    return nrm if nrm @ ninterp > 0 else -nrm


def test_smooth_tangent_plane_continuous_across_edges(smooth_scene: Scene) -> None:
    sc = smooth_scene
    flat = Scene(sc.vertices, sc.faces, sc.normals)  # h = 0: the faceted base mesh
    eps = 1e-6
    worst, worst_flat = 0.0, np.inf
    for fa, fb, a, b in _edge_pairs(sc.faces)[::3]:
        for t in (0.25, 0.5, 0.8):
            n1 = _fd_normal(sc, fa, sc.faces[fa], a, b, t, eps)
            n2 = _fd_normal(sc, fb, sc.faces[fb], a, b, t, eps)
            worst = max(worst, float(np.arccos(np.clip(n1 @ n2, -1, 1))))
            m1 = _fd_normal(flat, fa, sc.faces[fa], a, b, t, eps)
            m2 = _fd_normal(flat, fb, sc.faces[fb], a, b, t, eps)
            worst_flat = min(worst_flat, float(np.arccos(np.clip(m1 @ m2, -1, 1))))
    # One-sided differences with step 1e-6 leave an O(1e-6) error in each normal; a kink
    # would show the dihedral angle of the base mesh (> 0.1 rad here).
    assert worst < 1e-4, worst
    assert worst_flat > 0.1


# -- noise -------------------------------------------------------------------------------

def test_noise_permutation_is_fixed_and_a_permutation() -> None:
    p = noise_permutation(0)
    assert sorted(p) == list(range(256))
    assert noise_permutation(0) == p and noise_permutation(1) != p
    # Pinned: the same table on every platform (pure-integer splitmix64 + Fisher-Yates).
    assert p[:8] == PINNED_PERM0
    # The generator is the published splitmix64: its first output from state 0.
    assert _splitmix64(0)[1] == 0xE220A8397B1DCDAF


PINNED_PERM0 = [99, 179, 124, 78, 196, 203, 221, 113]  # regression pin of seed 0


def test_noise_deterministic_by_seed() -> None:
    v, f, n = _sphere_mesh(1)

    def heights(seed: int) -> np.ndarray:
        spec = {"type": "noise", "amplitude": 0.1, "frequency": 3.0, "octaves": 4, "seed": seed}
        return _dense_heights(Scene(v, f, n, displacement=spec), per_face=20)

    a, b, c = heights(11), heights(11), heights(12)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).mean() > 0.1 * np.abs(a).mean()


def test_noise_continuous_across_faces() -> None:
    """Noise is a function of the 3-D base point: equal on both faces of an edge."""
    v, f, n = _sphere_mesh(1)
    sc = Scene(v, f, n, displacement={"type": "noise", "amplitude": 1.0, "frequency": 5.0})
    fa, fb, a, b = _edge_pairs(sc.faces)[0]
    for t in (0.1, 0.5, 0.77):
        w = {a: 1.0 - t, b: t}
        ha = sc.heights(np.array([fa], np.int32), _bary_of(sc.faces[fa], w)[None])
        hb = sc.heights(np.array([fb], np.int32), _bary_of(sc.faces[fb], w)[None])
        assert ha[0] == pytest.approx(hb[0], abs=1e-13)


# -- bad specs ---------------------------------------------------------------------------

def _scene(spec, uv=True):
    v, f, n, uvs = _plane_mesh(2)
    return Scene(v, f, n, displacement=spec, uv=uvs if uv else None)


NOISE = {"type": "noise", "amplitude": 0.1, "frequency": 2.0}


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ({"type": "wobble"}, r"displacement\.type: unknown displacement type 'wobble'"),
        ({"type": "noise", "frequency": 2.0}, r"displacement\.amplitude: required"),
        ({**NOISE, "frequency": float("nan")}, r"displacement\.frequency: must be finite"),
        ({"type": "sum", "terms": [NOISE, {**NOISE, "octaves": 0}]},
         r"displacement\.terms\[1\]\.octaves: must be in \[1, 24\]"),
        ({**NOISE, "octaves": 2.5}, r"displacement\.octaves: must be an integer"),
        ({**NOISE, "turbulence": 1}, r"displacement\.turbulence: must be true or false"),
        ({**NOISE, "seed": -1}, r"displacement\.seed: must be in"),
        ({**NOISE, "colour": 3}, r"displacement: unknown field\(s\) \['colour'\]"),
        ({"type": "texture", "image": [1.0, 2.0, 3.0]},
         r"displacement\.image: expected a 2-D \(H, W\) height image, got shape \(3,\)"),
        ({"type": "texture", "image": [[1.0, float("inf")]]},
         r"displacement\.image: texel \[0, 1\] is inf"),
        ({"type": "texture", "image": [[1.0]], "wrap": "mirror"}, r"displacement\.wrap"),
        ({"type": "scale", "factor": 2.0, "of": {"type": "texture", "image": [[1.0]],
                                                  "scale": [1.0, 0.0]}},
         r"displacement\.of\.scale\[1\]: must be > 0"),
        ({"type": "smooth", "strength": 2}, r"unknown field\(s\) \['strength'\]"),
    ],
)
def test_bad_specs_name_the_field(spec, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        _scene(spec)


def test_texture_without_uv_names_the_field() -> None:
    spec = {"type": "sum", "terms": [NOISE, {"type": "texture", "image": [[0.0, 1.0]]}]}
    with pytest.raises(ValueError, match=r"uv: displacement\.terms\[1\] is a texture"):
        _scene(spec, uv=False)


# -- noise against a scalar reference of its definition --------------------------------------
def _perlin_reference(perm: list[int], x: float, y: float, z: float) -> float:
    """Perlin's improved noise exactly as written in 2002 (branches on the hash, math.floor),
    in Python doubles with the evaluator's order of operations."""
    import math

    def p(i: int) -> int:
        return perm[i & 255]

    def fade(t: float) -> float:
        return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)

    def lerp(t: float, a: float, b: float) -> float:
        return a + t * (b - a)

    def grad(h: int, x: float, y: float, z: float) -> float:
        h &= 15
        u = x if h < 8 else y
        v = y if h < 4 else (x if h in (12, 14) else z)
        return (u if h & 1 == 0 else -u) + (v if h & 2 == 0 else -v)

    fx, fy, fz = float(math.floor(x)), float(math.floor(y)), float(math.floor(z))
    X, Y, Z = int(fx) & 255, int(fy) & 255, int(fz) & 255
    x, y, z = x - fx, y - fy, z - fz
    u, v, w = fade(x), fade(y), fade(z)
    A, B = p(X) + Y, p(X + 1) + Y
    AA, AB, BA, BB = p(A) + Z, p(A + 1) + Z, p(B) + Z, p(B + 1) + Z
    return lerp(w, lerp(v, lerp(u, grad(p(AA), x, y, z), grad(p(BA), x - 1, y, z)),
                        lerp(u, grad(p(AB), x, y - 1, z), grad(p(BB), x - 1, y - 1, z))),
                lerp(v, lerp(u, grad(p(AA + 1), x, y, z - 1), grad(p(BA + 1), x - 1, y, z - 1)),
                     lerp(u, grad(p(AB + 1), x, y - 1, z - 1),
                          grad(p(BB + 1), x - 1, y - 1, z - 1))))


def _noise_reference(spec: dict, P: np.ndarray) -> float:
    perm = noise_permutation(spec["seed"])
    total, weight, freq = 0.0, 1.0, spec["frequency"]
    for o in range(spec["octaves"]):
        sx, sy, sz = o * 31.7, o * 17.3, o * 11.9
        n = _perlin_reference(perm, freq * P[0] + sx, freq * P[1] + sy, freq * P[2] + sz)
        total += weight * (abs(n) if spec["turbulence"] else n)
        weight *= spec["gain"]
        freq *= spec["lacunarity"]
    return spec["amplitude"] * total


@pytest.mark.parametrize("turbulence", [False, True])
def test_noise_bitwise_equals_the_branchy_reference(turbulence: bool) -> None:
    """The evaluator's table-driven gradients and inline floor give, bit for bit, the heights of
    Perlin's branchy code with libm floor: at lattice points, just off them (one ulp either
    side), negative coordinates, around 2^31 and beyond 2^52 (where floor is the identity)."""
    rng = np.random.default_rng(11)
    pts = [rng.uniform(-300, 300, 3) for _ in range(40)]
    pts += [np.array(q, float) for q in ([0, 0, 0], [1, 2, 3], [-1, -2, -3], [-0.5, 0.5, -7.0],
                                          [2.0**31, -(2.0**31), 2.0**31 - 1],
                                          [2.0**52, 3e16, -5e17],
                                          [2.0**52 - 0.5, -(2.0**52) + 0.5, 1e15 + 0.25])]
    ints = rng.integers(-50, 50, (20, 3)).astype(float)
    pts += [np.nextafter(ints[i], ints[i] + s) for i in range(20) for s in (-1.0, 1.0)]
    pts += list(ints)
    spec = {"type": "noise", "amplitude": 0.7, "frequency": 1.0, "octaves": 4, "seed": 3,
            "lacunarity": 2.0, "gain": 0.5, "turbulence": turbulence}
    # One triangle per point, the point its first corner; at barycentrics (1, 0, 0) the
    # evaluator's P = 1 * p0 + 0 * p1 + 0 * p2 is p0 exactly. Small and large points in two
    # scenes, the other corners a hundredth of the scene's extent away (not degenerate).
    h, ref = [], []
    small = [q for q in pts if np.abs(q).max() < 1e6]
    for group in (small, [q for q in pts if np.abs(q).max() >= 1e6]):
        e = max(1.0, 1e-2 * max(np.abs(q).max() for q in group))
        V = np.concatenate([np.stack([q, q + [e, 0, 0], q + [0, e, 0]]) for q in group])
        F = np.arange(len(V), dtype=np.int32).reshape(-1, 3)
        sc = Scene(V, F, np.tile([0.0, 0.0, 1.0], (len(V), 1)), displacement=spec)
        h.append(sc.heights(np.arange(len(group), dtype=np.int32),
                            np.tile([1.0, 0.0, 0.0], (len(group), 1))))
        P = V[F[:, 0]] * 1.0 + V[F[:, 1]] * 0.0 + V[F[:, 2]] * 0.0
        ref.append(np.array([_noise_reference(spec, q) for q in P]))
    h, ref = np.concatenate(h), np.concatenate(ref)
    assert np.isfinite(ref).all() and len(ref) == len(pts)
    assert h.tobytes() == ref.tobytes()
