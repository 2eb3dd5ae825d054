"""Property-based tests (hypothesis): every method that intersects the level-N micro-surface
agrees with the brute-force micro-surface (tests/brute.py) on random meshes, normal tilts up
to 25 degrees, displacement specs of every type, scales 1e-4 to 1e4, per-face N and rays
through grid vertices, through micro-edge midpoints, random chords and grazing rays.

Profiles (deterministic: derandomized, no example database): ``ci`` (the default: 40
examples per property, no shrinking, about 10 s of CPU in ``make test``) and ``long`` (300
examples, shrinking failures to a minimal counterexample) for local runs:

    HYPOTHESIS_PROFILE=long .venv/bin/python -m pytest -q tests/test_properties.py

A wrong answer is a miss where brute force hits (away from the silhouette), a hit where it
misses (away from the silhouette), or a hit farther or nearer than brute force's beyond the
method's precision. ``march`` approximates the limit surface, not the micro-surface, so it is
compared with nothing here (tests/test_march.py covers it).
"""

from __future__ import annotations

import functools
import json
import os

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

import dispbench as db
from dispbench.methods import registry

from brute import brute_force, height
from meshes import level_cells

# ci does not shrink: a known (xfail) failure then costs one example, not a search.
settings.register_profile("ci", max_examples=40, derandomize=True, database=None,
                          deadline=None, suppress_health_check=list(HealthCheck),
                          phases=[Phase.explicit, Phase.reuse, Phase.generate])
settings.register_profile("long", max_examples=300, derandomize=True, database=None,
                          deadline=None, suppress_health_check=list(HealthCheck))
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
# One example stream for every method's parametrization of a test (a fixed seed overrides
# derandomize's per-test digest, which hypothesis's pytest plugin makes differ per
# parametrization): each method still meets as many examples, the same ones, so a scene and
# its brute-force answers are built once per example and shared (_reference, _levels_scene).
EXAMPLES_SEED = 20001

# Methods compared with the micro-surface, and their precision in t: |dt| <= tol * extent /
# |cos|, extent the scene's largest coordinate. direct is double; pretess recomputes t in
# double on the micro-triangle Embree names, but Embree picks that triangle on the float32
# surface, so near a crease it may name a neighbour (float32: 2^-24 relative, with margin).
T_TOL = {"direct": 1e-9, "pretess": 1e-5, "vertexflat": 1e-5, "embree": 1e-5,
         "embreegrid": 1e-5}
SKIP = {"march": "approximates the limit surface, not the level-N micro-surface",
        "embreesubdiv": "Embree's own tessellation of the displaced surface, not the level-N "
                        "micro-surface"}
METHODS = registry.names()
# Rays within this |cos| of tangent may go either way in any exact arithmetic; they are not
# scored (nor rays that only touch a silhouette vertex or edge: see _ambiguous).
GRAZING_COS = 1e-3

# Known disagreements with brute force, keyed on the method. For direct, the counterexamples
# that showed wrong walks are fixed (tests/test_exact.py). The ones the ci profile found after
# that (direct, hier, cache; a ray through a base vertex of an icosphere at scale 1e-4, of a
# sheet's border, of a box) were lines that only touch the surface at that vertex: brute
# force's widened triangles call them hits, the watertight test misses, and _ambiguous's
# random 1e-6 nudges did not always separate the two. Its eight fixed nudges across the ray
# now do, so the watertight methods have no known failure here.
# Counterexamples: each failure prints the example's parameters, the ray and both answers
# (``pytest tests/test_properties.py --runxfail -k micro_surface``). Counterexamples the ci profile
# found (before EXAMPLES_SEED fixed one stream for all methods; each failure prints its own):
# - direct: sheet (8 faces), tilt up to 1.9 deg (nseed 2375), noise, scale 1e4, N = 5, a ray
#   through a grid vertex: o = (-18761.365220097046, -9656.180243018236, -82908.57433881405),
#   d = (20751.821252060054, 15656.108378913448, 83416.59954293999): direct misses, brute force
#   hits face 7 at t = 1. Shrunk (12 examples): icosphere, radial normals, constant h, scale
#   1e-4, N = 2, o = (6.993785210659787e-4, 3.7147605830837303e-4, 3.9290019590885425e-4),
#   d = (-6.555700044358487e-4, -3.444009060342376e-4, -3.220165270045888e-4): direct t = 1.18
#   (the far side), brute force 1.0.
# - pretess: icosphere (20 faces), tilt 1e-5 deg (nseed 386), constant h, scale 1e-2, N = 1,
#   o = (0.07993469346536287, -0.026958808075337713, -0.026431437029706788),
#   d = (-0.07993469345318686, 0.021543777627645234, 0.03519314036014222): a miss, brute force
#   hits face 6 at t = 1. Another (box, sphere h, scale 1e-4, N = 1, through a base-edge
#   midpoint): the watertight test on Embree's own float32 triangles and ray hits the
#   triangle Embree skips.
# - vertexflat: sheet, tilt 11 deg, noise, scale 1e-2, N = 1: t = 1.274 for brute force's 1.0.
KNOWN: dict[str, str] = {
    "pretess": "Embree (robust flag on) is not watertight at edges and vertices "
               "(harness/tools/embree_leak_repro.py): a property of the baseline (see above)",
    "vertexflat": "Embree through trimesh: not watertight at edges and vertices, as pretess",
    "embree": "native Embree 3 (robust flag on): not watertight at edges and vertices, as "
              "pretess (RenderKit/embree issues #174, #181, #381)",
    "embreegrid": "native Embree 3 grids (robust flag on): not watertight at edges and "
                  "vertices, as pretess",
}


def _mesh(kind: str, sub: int) -> tuple[np.ndarray, np.ndarray, bool]:
    if kind == "icosphere":
        m = trimesh.creation.icosphere(subdivisions=sub)
        return np.asarray(m.vertices), np.asarray(m.faces), True
    if kind == "box":
        m = trimesh.creation.box(extents=(1.0, 1.2, 0.8))
        v, f = trimesh.remesh.subdivide(m.vertices, m.faces)
        return np.asarray(v), np.asarray(f), True
    n = 2 + sub
    xs = np.linspace(-1, 1, n + 1)
    X, Y = np.meshgrid(xs, xs)
    v = np.stack([X.ravel(), Y.ravel(), 0.2 * np.sin(2 * X.ravel()) * Y.ravel()], axis=1)
    f = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            f += [[a, a + 1, a + n + 2], [a, a + n + 2, a + n + 1]]
    return v, np.asarray(f), False


def _normals(v: np.ndarray, f: np.ndarray, tilt_deg: float, seed: int) -> np.ndarray:
    base = np.asarray(trimesh.Trimesh(v, f, process=False).vertex_normals)
    rng = np.random.default_rng(seed)
    perp = np.cross(base, rng.normal(size=base.shape))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True)
    a = np.radians(rng.uniform(0, tilt_deg, len(v)))[:, None]
    return np.cos(a) * base + np.sin(a) * perp


def _spec(kind: str, closed: bool, s: float) -> dict:
    if closed:
        sphere = {"type": "sphere", "radius": 1.05 * s, "center": [0.03 * s, -0.02 * s, 0.0]}
    else:
        sphere = {"type": "sphere", "radius": 3.0 * s, "center": [0.3 * s, 0, -2.9 * s]}
    if kind == "constant":
        return {"type": "constant", "value": 0.03 * s}
    if kind == "sphere":
        return sphere
    if kind == "sum":
        return {"type": "sum", "terms": [{"type": "scale", "factor": 0.5, "of": sphere},
                                         {"type": "constant", "value": -0.01 * s}]}
    if kind == "noise":
        return {"type": "noise", "amplitude": 0.04 * s, "frequency": 2.0 / s, "octaves": 2,
                "seed": 3}
    return {"type": "smooth"}


scenes = st.builds(
    dict,
    mesh=st.sampled_from(["icosphere", "box", "sheet"]),
    sub=st.integers(0, 1),
    tilt=st.floats(0, 25),
    nseed=st.integers(0, 2**16),
    disp=st.sampled_from(["constant", "sphere", "sum", "noise", "smooth"]),
    log_scale=st.sampled_from([-4, -2, 0, 2, 4]),
    N=st.integers(1, 5),
    rseed=st.integers(0, 2**16),
)


def _build(p: dict) -> tuple[db.Scene, np.ndarray, np.ndarray, np.ndarray]:
    """The scene, and its level-N micro-triangles (T,3,3) with each one's base face."""
    s = 10.0 ** p["log_scale"]
    v, f, closed = _mesh(p["mesh"], p["sub"])
    n = _normals(v, f, p["tilt"], p["nseed"])
    spec = _spec(p["disp"], closed, s)
    if p["disp"] == "smooth" and p["tilt"] == 0:
        spec = {"type": "constant", "value": 0.0}
    sc = db.Scene(s * v, f, n, displacement=spec, name="prop")
    N = p["N"]
    g = level_cells(N).reshape(-1, 3) / N
    F = len(f)
    fid = np.repeat(np.arange(F), len(g))
    bary = np.tile(g, (F, 1))
    P = np.einsum("rq,rqd->rd", bary, sc.vertices[sc.faces[fid]])
    nn = np.einsum("rq,rqd->rd", bary, sc.normals[sc.faces[fid]])
    try:
        h = height(spec, P, nn)  # numpy where brute.py knows the type
    except KeyError:
        h = sc.heights(fid.astype(np.int32), bary)  # the C++ evaluator otherwise
    tris = (P + h[:, None] * nn).reshape(-1, 3, 3)
    return sc, tris, np.repeat(np.arange(F), N * N), g.reshape(-1, 3, 3)


RAYS_PER_KIND = 24


def _rays(sc: db.Scene, tris: np.ndarray, seed: int, count: int = RAYS_PER_KIND):
    """Rays from outside through grid vertices, micro-edge midpoints and random points of
    random micro-triangles, plus random chords."""
    rng = np.random.default_rng(seed)
    c = sc.vertices.mean(axis=0)
    R = 3.0 * sc.size
    pick = tris[rng.integers(0, len(tris), count)]
    vert = pick[np.arange(count), rng.integers(0, 3, count)]
    e = rng.integers(0, 3, count)
    mid = 0.5 * (pick[np.arange(count), e] + pick[np.arange(count), (e + 1) % 3])
    w = rng.dirichlet([1, 1, 1], count)
    inner = np.einsum("rq,rqd->rd", w, pick)
    targets = np.vstack([vert, mid, inner])
    o = rng.normal(size=targets.shape)
    o = c + R * o / np.linalg.norm(o, axis=1, keepdims=True)
    d = targets - o
    a, b = rng.normal(size=(count, 3)), rng.normal(size=(count, 3))
    a = c + R * a / np.linalg.norm(a, axis=1, keepdims=True)
    b = c + 0.3 * sc.size * b
    return np.vstack([o, a]), np.vstack([d, b - a])


def _ambiguous(tris, o, d, t_ref, extent, seed, copies: int = 4):
    """Rays whose brute-force hit or miss flips, or whose first hit jumps, when the ray is
    moved by 1e-6 of the extent (a few seeded copies and eight fixed ones): lines that only
    touch the surface at a silhouette vertex or edge, where any rounding may go either way.
    Not scored."""
    rng = np.random.default_rng(seed)
    flip = np.zeros(len(o), bool)
    # Random shifts, then eight across the ray 45 degrees apart: a line through a vertex of an
    # open border (the sheets) flips for some shift whenever the border's outside spans more
    # than 45 degrees around it, which random shifts alone can miss.
    dn = d / np.linalg.norm(d, axis=1, keepdims=True)
    e1 = np.cross(dn, np.where(np.abs(dn[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(dn, e1)
    across = [np.cos(a) * e1 + np.sin(a) * e2 for a in np.arange(8) * np.pi / 4]
    for k in range(copies + len(across)):
        shift = rng.normal(size=o.shape) if k < copies else across[k - copies]
        shift = shift * (1e-6 * extent / np.linalg.norm(shift, axis=1, keepdims=True))
        t, _ = brute_force(tris, o + shift, d)
        flip |= np.isfinite(t) != np.isfinite(t_ref)
        # The first hit jumps (the line touches a fold at a vertex or edge, then enters on).
        with np.errstate(invalid="ignore"):
            flip |= np.abs(t - t_ref) * np.linalg.norm(d, axis=1) > 1e-3 * extent
    return flip


def _wrong(h, t_ref, tri_ref, tris, o, d, tol, extent, ambiguous=None):
    """Indices of wrong answers (see the module docstring)."""
    dn = d / np.linalg.norm(d, axis=1, keepdims=True)
    ref_hit = np.isfinite(t_ref)
    nrm = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    cos = np.where(ref_hit, np.abs(np.einsum("ij,ij->i", dn, nrm[np.maximum(tri_ref, 0)])), 1.0)
    cos_m = np.where(h.hit, np.abs(np.einsum("ij,ij->i", dn, h.normal)), 1.0)
    graze = (cos < GRAZING_COS) | (cos_m < GRAZING_COS)
    # A hit near the silhouette: the ray nearly misses the surface (within tolerance).
    t_tol = tol * extent / np.maximum(np.minimum(cos, cos_m), GRAZING_COS) \
        / np.linalg.norm(d, axis=1)
    miss = ref_hit & ~h.hit
    extra = ~ref_hit & h.hit
    both = ref_hit & h.hit
    off = np.zeros(len(o), bool)
    off[both] = np.abs(h.t[both] - t_ref[both]) > t_tol[both]
    bad = (miss | extra | off) & ~graze
    if ambiguous is not None:
        bad &= ~ambiguous
    return np.flatnonzero(bad)


def _methods():
    out = []
    for name in METHODS:
        if name in SKIP:
            out.append(pytest.param(name, marks=pytest.mark.skip(reason=SKIP[name])))
        elif name in KNOWN:
            # Embree's leaks: every example stream finds them.
            out.append(pytest.param(name, marks=pytest.mark.xfail(strict=True,
                                                                  reason=KNOWN[name])))
        else:
            out.append(name)
    return out


@pytest.mark.parametrize("name", _methods())
@seed(EXAMPLES_SEED)
@given(p=scenes)
def test_equals_the_micro_surface(name, p):
    """All rays, including those exactly through grid vertices and micro-edge midpoints."""
    _check_method(name, p, through_grid=True)


@pytest.mark.parametrize("name", [n if n not in SKIP else pytest.param(
    n, marks=pytest.mark.skip(reason=SKIP[n])) for n in METHODS])
@seed(EXAMPLES_SEED)
@given(p=scenes)
def test_equals_the_micro_surface_off_the_grid(name, p):
    """Rays through random points of micro-triangles and random chords only: no known
    failure, for any method (Embree's leaks need a ray through an edge or a vertex)."""
    _check_method(name, p, through_grid=False)


# The scene, rays and brute-force answers of each example, by example: hypothesis's
# derandomized stream hands every method's parametrization the same examples, so each method
# after the first reuses them instead of rebuilding the scene (its tight bounds) and rerunning
# brute force five times. The arrays are read-only, so no method can alter another's input.
_REFERENCES: dict[str, tuple] = {}


@functools.cache
def _built(p_json: str) -> tuple[db.Scene, np.ndarray, np.ndarray, np.ndarray]:
    """_build of one example, once for both ray families (on and off the grid): a smooth
    scene's tight bounds dominate this file's time (about a second each)."""
    return _build(json.loads(p_json))


def _reference(p: dict, through_grid: bool) -> tuple:
    """(scene, micro-triangles, their base faces, o, d, brute-force t and triangle, extent,
    ambiguous rays) of one example."""
    key = json.dumps([p, through_grid], sort_keys=True)
    if key not in _REFERENCES:
        sc, tris, face_of, _ = _built(json.dumps(p, sort_keys=True))
        o, d = _rays(sc, tris, p["rseed"])
        if not through_grid:
            # The first two groups aim at grid vertices and micro-edge midpoints.
            o, d = o[2 * RAYS_PER_KIND:], d[2 * RAYS_PER_KIND:]
        t_ref, idx = brute_force(tris, o, d)
        extent = float(np.abs(sc.vertices).max() + np.abs(sc.h_hi).max()
                       + np.abs(sc.h_lo).max())
        amb = _ambiguous(tris, o, d, t_ref, extent, p["rseed"])
        arrays = (tris, face_of, o, d, t_ref, idx, amb)
        for a in arrays:
            a.setflags(write=False)
        _REFERENCES[key] = (sc, *arrays[:6], extent, amb)
    return _REFERENCES[key]


def _check_method(name: str, p: dict, through_grid: bool) -> None:
    if name == "vertexflat":
        p = {**p, "N": 1}
    sc, tris, face_of, o, d, t_ref, idx, extent, amb = _reference(p, through_grid)
    params = {"threads": 1} if name == "vertexflat" else {"N": p["N"], "threads": 1}
    m = db.method(name, **params)
    m.prepare(sc)
    h = m.trace(o, d)
    assert h.stats.get("overruns", 0) == 0, h.stats
    # Most rays are scored, and many of them hit (the test has teeth).
    assert amb.mean() <= 0.5 and (np.isfinite(t_ref) & ~amb).sum() >= 0.25 * len(o), p
    bad = _wrong(h, t_ref, idx, tris, o, d, T_TOL.get(name, 1e-5), extent, amb)
    if bad.size:
        i = int(bad[0])
        pytest.fail("wrong answer: " + json.dumps({
            "scene": p, "method": name, "wrong": int(bad.size), "of": len(o),
            "o": o[i].tolist(), "d": d[i].tolist(), "t": float(h.t[i]),
            "t_brute": float(t_ref[i]), "prim": int(h.prim[i]),
            "prim_brute": int(face_of[idx[i]]) if idx[i] >= 0 else -1}))


# The tilted normals of the per-face-levels scenes come from this many seeds in the ci profile
# (a scene, and its bounds, is then shared by the examples drawing its seed; the levels and
# rays still come from each example's own seed), from 2^16 in the long profile.
NORMAL_SEEDS = 3 if os.environ.get("HYPOTHESIS_PROFILE", "ci") == "ci" else 2**16


def _levels(disp: list[str]):
    return st.builds(dict, sub=st.integers(0, 1), lo=st.integers(1, 4), hi=st.integers(1, 40),
                     seed=st.integers(0, 2**16), nseed=st.integers(0, NORMAL_SEEDS - 1),
                     disp=st.sampled_from(disp))


@pytest.mark.parametrize("name", ["direct", "pretess"])
@seed(EXAMPLES_SEED)
@given(p=_levels(["sphere", "sum"]))
def test_per_face_levels_closed(name, p):
    """Per-face N (random per face): the closed micro-surface has no leak from the inside."""
    _no_leak(name, p)


@pytest.mark.parametrize("name", ["direct", "pretess"])
# A smooth scene's tight bounds cost about 1 s to build (datasets' face_bound budget), so the
# ci profile draws a quarter of its examples here; the long profile keeps all of them.
@settings(max_examples=max(10, settings.default.max_examples // 4)
          if os.environ.get("HYPOTHESIS_PROFILE", "ci") == "ci" else settings.default.max_examples)
@seed(EXAMPLES_SEED)
@given(p=_levels(["smooth"]))
def test_per_face_levels_closed_smooth(name, p):
    """As above with the smooth displacement (tilted normals)."""
    _no_leak(name, p)


@functools.cache
def _levels_scene(sub: int, disp: str, nseed: int) -> db.Scene:
    """The closed scene of a per-face-levels example (normals tilted from ``nseed`` when
    smooth), built once for both methods and every example drawing it (a smooth scene's
    bounds take about a second)."""
    mesh = trimesh.creation.icosphere(subdivisions=sub)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    n = _normals(v, f, 15.0, nseed) if disp == "smooth" else v
    return db.Scene(v, f, n, displacement=_spec(disp, True, 1.0), name="prop-levels")


def _no_leak(name: str, p: dict) -> None:
    sc = _levels_scene(p["sub"], p["disp"], p["nseed"] if p["disp"] == "smooth" else 0)
    f = sc.faces
    rng = np.random.default_rng(p["seed"])
    lo, hi = sorted((p["lo"], p["hi"]))
    N = rng.integers(lo, hi + 1, len(f)).astype(np.int32)
    d = rng.normal(size=(400, 3))
    o = np.zeros_like(d) + rng.normal(scale=0.05, size=(1, 3))
    m = db.method(name, N=N, threads=1)
    m.prepare(sc)
    h = m.trace(o, d)
    assert h.hit.all(), {"scene": p, "N": N.tolist(), "leaks": int((~h.hit).sum()),
                         "d": d[~h.hit][:1].tolist(), "o": o[0].tolist()}
