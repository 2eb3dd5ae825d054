"""Bad input gets a clear ValueError naming the problem (and the index where one applies)."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db


@pytest.fixture(scope="module")
def base():
    s = db.scene("icosphere")
    return s.vertices.copy(), s.faces.copy(), s.normals.copy()


def _scene(v, f, n, **kw):
    kw.setdefault("displacement", {"type": "constant", "value": 0.01})
    return db.Scene(v, f, n, **kw)


@pytest.mark.parametrize("field", ["vertices", "normals"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_mesh(base, field, bad):
    v, f, n = (a.copy() for a in base)
    (v if field == "vertices" else n)[5, 1] = bad
    with pytest.raises(ValueError, match=rf"{field}: row 5 holds NaN or inf"):
        _scene(v, f, n)


def test_faces_out_of_range(base):
    v, f, n = (a.copy() for a in base)
    f[7, 2] = len(v)
    with pytest.raises(ValueError, match=r"faces: face 7 .* out of range"):
        _scene(v, f, n)
    f[7, 2] = -1
    with pytest.raises(ValueError, match=r"faces: face 7"):
        _scene(v, f, n)


@pytest.mark.parametrize(
    "which, shape, msg",
    [("vertices", (12, 2), r"vertices: expected shape \(n, 3\)"),
     ("faces", (20, 4), r"faces: expected shape \(F, 3\)"),
     ("normals", (11, 3), r"normals: expected 12 rows")],
)
def test_wrong_shapes(base, which, shape, msg):
    v, f, n = (a.copy() for a in base)
    arrays = {"vertices": v, "faces": f, "normals": n}
    arrays[which] = np.zeros(shape, arrays[which].dtype)
    with pytest.raises(ValueError, match=msg):
        _scene(arrays["vertices"], arrays["faces"], arrays["normals"])


def test_normals_against_their_face(base):
    v, f, n = (a.copy() for a in base)
    n[3] = -n[3]
    with pytest.raises(ValueError, match=r"normals: the normal of vertex 3 points against face"):
        _scene(v, f, n)


def test_flipped_winding(base):
    v, f, n = (a.copy() for a in base)
    f[4] = f[4, ::-1]
    with pytest.raises(ValueError, match=r"against face 4"):
        _scene(v, f, n)


def test_unknown_displacement_type(base):
    with pytest.raises(ValueError, match=r"displacement.type: unknown displacement type 'wobble'"):
        _scene(*base, displacement={"type": "wobble"})
    with pytest.raises(ValueError, match=r"displacement.terms\[1\].type: unknown"):
        _scene(*base, displacement={"type": "sum", "terms": [
            {"type": "constant", "value": 0.0}, {"type": "nope"}]})


@pytest.mark.parametrize(
    "spec, msg",
    [({"type": "constant"}, r"displacement.value: required field is missing"),
     ({"type": "constant", "value": float("nan")}, r"displacement.value: must be finite"),
     ({"type": "sphere", "radius": -1}, r"displacement.radius: must be > 0"),
     ({"type": "sphere", "radius": 1, "center": [0, 0]}, r"displacement.center: must be a list"),
     ({"type": "constant", "value": 0, "bogus": 1}, r"unknown field\(s\) \['bogus'\]"),
     ("sphere", r"displacement: must be a dict")],
)
def test_bad_spec_fields(base, spec, msg):
    with pytest.raises(ValueError, match=msg):
        _scene(*base, displacement=spec)


def test_displacement_outside_h_range(base):
    with pytest.raises(ValueError, match=r"displacement outside h_range at face 0"):
        _scene(*base, displacement={"type": "constant", "value": 0.2}, h_range=(-0.1, 0.1))
    with pytest.raises(ValueError, match=r"h_range: lo > hi at face 0"):
        _scene(*base, h_range=(0.1, -0.1))
    # A range that holds the heights is accepted and used as the bound.
    s = _scene(*base, displacement={"type": "constant", "value": 0.05}, h_range=(0.0, 0.1))
    assert s.h_lo.max() <= 0.0 and s.h_hi.min() >= 0.1


@pytest.fixture(scope="module")
def prepared():
    m = db.method("direct", N=4, threads=1)
    m.prepare(db.scene("icosphere"))
    return m


@pytest.mark.parametrize("field", ["origins", "directions"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_rays(prepared, field, bad):
    o = np.zeros((6, 3))
    d = np.tile([1.0, 0.0, 0.0], (6, 1))
    (o if field == "origins" else d)[4, 0] = bad
    with pytest.raises(ValueError, match=rf"{field}: row 4 holds NaN or inf"):
        prepared.trace(o, d)


def test_zero_length_direction(prepared):
    d = np.tile([0.0, 0.0, 1.0], (5, 1))
    d[2] = 0
    with pytest.raises(ValueError, match=r"directions: ray 2 has a zero-length direction"):
        prepared.trace(np.zeros((5, 3)), d)


def test_ray_shapes_and_ranges(prepared):
    with pytest.raises(ValueError, match=r"directions: expected shape \(5, 3\)"):
        prepared.trace(np.zeros((5, 3)), np.ones((4, 3)))
    with pytest.raises(ValueError, match=r"origins: expected shape \(n, 3\)"):
        prepared.trace(np.zeros((5, 2)), np.ones((5, 2)))
    with pytest.raises(ValueError, match=r"t_min > t_max for ray 0"):
        prepared.trace(np.zeros((3, 3)), np.ones((3, 3)), t_min=2.0, t_max=1.0)
    with pytest.raises(ValueError, match=r"t_max: ray 1 has NaN"):
        prepared.trace(np.zeros((3, 3)), np.ones((3, 3)), t_max=[1.0, np.nan, 1.0])


@pytest.mark.parametrize("N, msg", [(0, r"N: must be >= 1"), (-3, r"N: must be >= 1"),
                                    (2.5, r"N: must be an integer"),
                                    (4.0, r"N: must be an integer, got the float"),
                                    ("8", r"N: must be an integer"),
                                    (True, r"N: must be an integer")])
def test_bad_level(N, msg):
    with pytest.raises(ValueError, match=msg):
        db.method("direct", N=N)


def test_bad_threads_and_unknown_parameters():
    with pytest.raises(ValueError, match=r"threads: must be an integer >= 0"):
        db.method("direct", N=4, threads=-1)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['colour'\]"):
        db.method("direct", N=4, colour="red")
    with pytest.raises(ValueError, match=r"unknown method 'nonesuch'"):
        db.method("nonesuch")
    with pytest.raises(ValueError, match=r"unknown scene 'nonesuch'"):
        db.scene("nonesuch")


def test_trace_before_prepare():
    with pytest.raises(RuntimeError, match=r"prepare\(scene\) before trace"):
        db.method("direct", N=4).trace(np.zeros((1, 3)), np.ones((1, 3)))


def test_any_real_dtype_is_accepted(base):
    v, f, n = base
    s32 = db.Scene(v.astype(np.float32), f.astype(np.int64), n.astype(np.float32),
                   displacement={"type": "constant", "value": 0.0})
    assert s32.vertices.dtype == np.float64 and s32.faces.dtype == np.int32
    with pytest.raises(ValueError, match=r"faces: must hold integer vertex indices"):
        db.Scene(v, f + 0.5, n)
