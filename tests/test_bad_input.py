# ruff: noqa: E501 - a table of cases reads best one case per line
"""The bad-input suite: one table of bad or extreme inputs across Scene, displacement specs,
method parameters, rays, per-face levels, the raw C++ bindings, suite files and CLI
arguments. Each case must end in a ValueError (RuntimeError / MemoryError where stated) whose
message names the field and, for arrays, the index; or in a correct answer, which the case's
code asserts itself. Cases that could crash the interpreter or hang (they did before the
boundary checks) run in a fresh interpreter with a time limit (one for all of them, each case
in its own namespace; a crash or hang is its case's outcome and a new interpreter takes up at
the next case); the rest run in this process.

``python tests/test_bad_input.py [--all-subprocess]`` prints the outcome of every case against
whichever dispbench the interpreter imports (the "before / after" table of the closing note).
"""

from __future__ import annotations

import functools
import re
import subprocess
import sys
import textwrap
from dataclasses import dataclass

import pytest

from dispbench.methods import registry

# Shared set-up of every case: the icosphere's arrays, scene/rays/method helpers.
PRELUDE = r'''
import json, os, tempfile
import numpy as np
import dispbench as db
from dispbench.datasets import Rays, Scene
ICO = db.scene("icosphere")
V, F, NRM = ICO.vertices.copy(), ICO.faces.copy(), ICO.normals.copy()
CONST = {"type": "constant", "value": 0.01}
nan, inf = float("nan"), float("inf")  # as repr() writes them in the spec cases
_PREP = {}

def scene(v=None, f=None, n=None, **kw):
    kw.setdefault("displacement", CONST)
    return Scene(V if v is None else v, F if f is None else f, NRM if n is None else n, **kw)

def mod(a, idx, val):
    a = np.array(a, dtype=np.result_type(a, np.asarray(val)))
    a[idx] = val
    return a

def prepared(name="direct", **kw):
    key = (name, tuple(sorted(kw.items())))
    if key not in _PREP:
        kw.setdefault("N", 4)
        kw.setdefault("threads", 1)
        m = db.method(name, **kw)
        m.prepare(ICO)
        _PREP[key] = m
    return _PREP[key]

def centre_rays(n=64, seed=0, scale=1.0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return np.zeros((n, 3)), d / np.linalg.norm(d, axis=1, keepdims=True) * scale

def write(text, suffix=".toml"):
    fd, p = tempfile.mkstemp(suffix=suffix)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    return p

def suite(text):
    from dispbench.harness.suite import load_suite
    return load_suite(write(textwrap.dedent(text)))

GOOD_SWEEP = 'methods = ["direct"]\nscenes = ["icosphere"]\nraysets = ["primary"]\nthreads = [1]\nN = [2]\n'

def cli(*argv):
    import contextlib, io
    from dispbench.harness.cli import main
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            rc = main(list(argv))
        except SystemExit as e:
            rc = e.code
    msg = err.getvalue().strip().splitlines()
    if rc:
        raise ValueError(f"exit {rc}: {msg[-1] if msg else ''}")
    return rc

def raw_tracer(**over):
    from dispbench.datasets._displacement import SceneData
    from dispbench.methods.direct._direct import DirectTracer
    args = {**ICO.core_arrays(), "h_lo": ICO.h_lo, "h_hi": ICO.h_hi}
    N = over.pop("N", np.full(ICO.num_faces, 4, np.int32))
    args.update(over)
    return DirectTracer(scene=SceneData(**args), N=N)
import textwrap
'''


@dataclass(frozen=True)
class Case:
    """One bad input: its code, the expected message (None: must succeed), and how it runs."""

    id: str
    code: str
    match: str | None
    exc: str = "ValueError"
    sub: bool = False  # could crash or hang: run in a subprocess with a time limit


def C(id: str, code: str, match: str | None, exc: str = "ValueError", sub: bool = False) -> Case:
    return Case(id, textwrap.dedent(code).strip(), match, exc, sub)


OK = None
CASES: list[Case] = []
add = CASES.append

# -- Scene: mesh arrays -------------------------------------------------------------------------
for fld, arg in (("vertices", "v"), ("normals", "n")):
    src = "V" if fld == "vertices" else "NRM"
    for bad in ("np.nan", "np.inf", "-np.inf"):
        add(C(f"scene-{fld}-{bad}", f"scene({arg}=mod({src}, (5, 1), {bad}))",
              rf"{fld}\[5\] is not finite"))
    add(C(f"scene-{fld}-complex", f"scene({arg}={src} + 0j)", rf"{fld}: .*complex"))
    add(C(f"scene-{fld}-strings", f"scene({arg}={src}.astype(str))", rf"{fld}: .*strings"))
    add(C(f"scene-{fld}-object", f"scene({arg}={src}.astype(object))", rf"{fld}: .*objects"))
    add(C(f"scene-{fld}-bool", f"scene({arg}={src} > 0)", rf"{fld}: .*booleans"))
    add(C(f"scene-{fld}-none", f"Scene(**{{'vertices': V, 'faces': F, 'normals': NRM, "
          f"'{fld}': None}})", rf"{fld}: required"))
    add(C(f"scene-{fld}-ragged", f"scene({arg}=[[0, 0, 1], [0, 1]])", rf"{fld}: not a numeric"))
    add(C(f"scene-{fld}-shape", f"scene({arg}={src}[:, :2])", rf"{fld}: expected shape"))
add(C("scene-vertices-1e200", "scene(v=V * 1e200)", r"vertices\[0\] = .* exceeds 1e\+100"))
add(C("scene-normals-x1e20", "scene(n=NRM * 1e20)", r"normals\[0\] = .*length is outside"))
add(C("scene-normals-x1e200", "scene(n=NRM * 1e200)", r"normals\[0\] = .*length is outside"))
add(C("scene-normals-x1e-10", "scene(n=NRM * 1e-10)", r"normals\[0\] = .*length is outside"))
add(C("scene-normals-zero-row", "scene(n=mod(NRM, 3, 0.0))", r"normals\[3\] = .*length"))
add(C("scene-normals-rows", "scene(n=NRM[:11])", r"normals: expected 12 rows"))
add(C("scene-normal-flipped", "scene(n=mod(NRM, 3, -NRM[3]))",
      r"normals: the normal of vertex 3 points against face"))
add(C("scene-winding-flipped", "f = F.copy(); f[4] = f[4, ::-1]; scene(f=f)", r"against face 4"))
add(C("scene-faces-high", "scene(f=mod(F, (7, 2), 12))", r"faces: face 7 .* out of range"))
add(C("scene-faces-negative", "scene(f=mod(F, (7, 2), -1))", r"faces: face 7 .* out of range"))
add(C("scene-faces-2**32+3", "scene(f=mod(F.astype(np.int64), (7, 2), 2**32 + 3))",
      r"faces: face 7 .* out of range"))
add(C("scene-faces-fractional", "scene(f=F + 0.5)", r"faces: must hold integer"))
add(C("scene-faces-nan", "scene(f=mod(F.astype(float), (2, 0), np.nan))",
      r"faces: must hold integer"))
add(C("scene-faces-shape", "scene(f=np.zeros((20, 4), int))", r"faces: expected shape \(F, 3\)"))
add(C("scene-faces-empty", "scene(f=np.zeros((0, 3), int))", r"faces: the mesh has no faces"))
add(C("scene-faces-strings", "scene(f=F.astype(str))", r"faces: .*strings"))
add(C("scene-faces-complex", "scene(f=F + 0j)", r"faces: .*complex"))
add(C("scene-faces-object", "scene(f=F.astype(object))", r"faces: .*objects"))
add(C("scene-faces-bool", "scene(f=F > 3)", r"faces: .*booleans"))
add(C("scene-faces-degenerate", "f = F.copy(); f[4, 1] = f[4, 0]; scene(f=f)",
      r"faces: face 4 is degenerate"))
add(C("scene-faces-none", "Scene(V, None, NRM)", r"faces: required"))
add(C("scene-float32-int64-accepted",
      "s = Scene(V.astype(np.float32), F.astype(np.int64), NRM.astype(np.float32), "
      "displacement=CONST); assert s.vertices.dtype == np.float64 and s.faces.dtype == np.int32",
      OK))
# uv, meta
TEX = ('{"type": "texture", "image": np.arange(16.0).reshape(4, 4) / 16}')
add(C("scene-uv-shape", "scene(uv=np.zeros((12, 3)))", r"uv: expected shape \(12, 2\)"))
add(C("scene-uv-nan", "scene(uv=mod(np.zeros((12, 2)), (2, 1), np.nan))", r"uv\[2\] is not finite"))
add(C("scene-uv-x1e300", f"scene(uv=np.full((12, 2), 0.5) * 1e300, displacement={TEX})",
      r"uv\[0\] = .* exceeds"))
add(C("scene-uv-complex", "scene(uv=np.zeros((12, 2)) + 1j)", r"uv: .*complex"))
add(C("scene-uv-strings", "scene(uv=np.zeros((12, 2)).astype(str))", r"uv: .*strings"))
add(C("scene-texture-without-uv", f"scene(displacement={TEX})", r"uv: .* texture"))
add(C("scene-meta-not-dict", "scene(meta=[1, 2])", r"meta: must be a dict"))
# h_range
add(C("scene-h_range-not-pair", "scene(h_range=0.1)", r"h_range: must be a pair"))
add(C("scene-h_range-triple", "scene(h_range=(0, 1, 2))", r"h_range: must be a pair"))
add(C("scene-h_range-lo>hi", "scene(h_range=(0.1, -0.1))", r"h_range: lo > hi at face 0"))
add(C("scene-h_range-nan", "scene(h_range=(np.nan, 1.0))", r"h_range\[0\]\[0\] is not finite"))
add(C("scene-h_range-inf", "scene(h_range=(0.0, np.inf))", r"h_range\[1\]\[0\] is not finite"))
add(C("scene-h_range-shape", "scene(h_range=(np.zeros(7), 1.0))",
      r"h_range\[0\]: expected a scalar or shape \(20,\)"))
add(C("scene-h_range-strings", "scene(h_range=('0', '1'))", r"h_range\[0\]: .*strings"))
add(C("scene-h_range-complex", "scene(h_range=(0j, 1.0))", r"h_range\[0\]: .*complex"))
add(C("scene-h_range-below-constant", "scene(displacement={'type': 'constant', 'value': 0.2}, "
      "h_range=(-0.1, 0.1))", r"h_range: at face 0, .* does not contain"))
add(C("scene-h_range-noise-20%-small", """
    spec = {"type": "noise", "amplitude": 0.05, "frequency": 40.0, "octaves": 1}
    h = ICO.heights(np.repeat(np.arange(20), 4000), np.random.default_rng(0).dirichlet(
        [1, 1, 1], 80000))
    lo, hi = float(h.min()), float(h.max())
    scene(displacement=spec, h_range=(lo * 0.8, hi * 0.8))
    """.replace("ICO.heights", "scene(displacement=spec).heights"),
    r"h_range: at face \d+, .* does not contain"))
add(C("scene-h_range-wide-accepted",
      "s = scene(displacement={'type': 'constant', 'value': 0.05}, h_range=(-1.0, 1.0)); "
      "assert s.h_lo.max() <= -1.0 and s.h_hi.min() >= 1.0", OK))
add(C("scene-heights-face-out-of-range", "ICO.heights(np.array([99]), np.ones((1, 3)) / 3)",
      r"face_ids\[0\] = 99 exceeds", sub=True))
add(C("scene-heights-face-negative", "ICO.heights(np.array([0, -5]), np.ones((2, 3)) / 3)",
      r"face_ids\[1\] = -5 is below", sub=True))
add(C("scene-heights-bary-shape", "ICO.heights(np.array([0, 1]), np.ones((2, 2)) / 3)",
      r"bary: expected shape \(2, 3\)"))
add(C("scene-heights-bary-nan", "ICO.heights(np.array([0]), np.array([[np.nan, 0.5, 0.5]]))",
      r"bary\[0\] is not finite"))

# -- displacement specs -------------------------------------------------------------------------
SPECS = [
    ("unknown-type", {"type": "wobble"}, r"displacement.type: unknown displacement type 'wobble'"),
    ("nested-unknown", {"type": "sum", "terms": [{"type": "constant", "value": 0.0},
                                                 {"type": "nope"}]},
     r"displacement.terms\[1\].type: unknown"),
    ("missing-value", {"type": "constant"}, r"displacement.value: required field is missing"),
    ("value-nan", {"type": "constant", "value": float("nan")}, r"displacement.value: must be finite"),
    ("value-inf", {"type": "constant", "value": float("inf")}, r"displacement.value: must be finite"),
    ("value-string", {"type": "constant", "value": "1"}, r"displacement.value: must be a number"),
    ("value-bool", {"type": "constant", "value": True}, r"displacement.value: must be a number"),
    ("value-complex", {"type": "constant", "value": 1j}, r"displacement.value: must be a number"),
    ("value-none", {"type": "constant", "value": None}, r"displacement.value: must be a number"),
    ("value-10**400", {"type": "constant", "value": 10**400}, r"displacement.value: .*overflows"),
    ("radius-negative", {"type": "sphere", "radius": -1}, r"displacement.radius: must be > 0"),
    ("radius-zero", {"type": "sphere", "radius": 0}, r"displacement.radius: must be > 0"),
    ("radius-string", {"type": "sphere", "radius": "1"}, r"displacement.radius: must be a number"),
    ("center-short", {"type": "sphere", "radius": 1, "center": [0, 0]},
     r"displacement.center: must be a list"),
    ("center-nan", {"type": "sphere", "radius": 1, "center": [0, float("nan"), 0]},
     r"displacement.center\[1\]: must be finite"),
    ("unknown-field", {"type": "constant", "value": 0, "bogus": 1}, r"unknown field\(s\) \['bogus'\]"),
    ("spec-string", "sphere", r"displacement: must be a dict"),
    ("spec-list", [1, 2], r"displacement: must be a dict"),
    ("sum-empty", {"type": "sum", "terms": []}, r"displacement.terms: must be a non-empty list"),
    ("sum-not-list", {"type": "sum", "terms": 3}, r"displacement.terms: must be a non-empty list"),
    ("scale-no-of", {"type": "scale", "factor": 2}, r"displacement.of: required field is missing"),
    ("scale-factor-nan", {"type": "scale", "factor": float("nan"),
                          "of": {"type": "constant", "value": 0}}, r"displacement.factor: must be finite"),
    ("noise-no-amplitude", {"type": "noise", "frequency": 1}, r"displacement.amplitude: required"),
    ("noise-frequency-0", {"type": "noise", "amplitude": 0.1, "frequency": 0},
     r"displacement.frequency: must be > 0"),
    ("noise-octaves-0", {"type": "noise", "amplitude": 0.1, "frequency": 1, "octaves": 0},
     r"displacement.octaves: must be in \[1, 24\]"),
    ("noise-octaves-25", {"type": "noise", "amplitude": 0.1, "frequency": 1, "octaves": 25},
     r"displacement.octaves: must be in \[1, 24\]"),
    ("noise-octaves-2.5", {"type": "noise", "amplitude": 0.1, "frequency": 1, "octaves": 2.5},
     r"displacement.octaves: must be an integer"),
    ("noise-octaves-string", {"type": "noise", "amplitude": 0.1, "frequency": 1, "octaves": "4"},
     r"displacement.octaves: must be an integer"),
    ("noise-seed-negative", {"type": "noise", "amplitude": 0.1, "frequency": 1, "seed": -1},
     r"displacement.seed: must be in"),
    ("noise-seed-2**64", {"type": "noise", "amplitude": 0.1, "frequency": 1, "seed": 2**64},
     r"displacement.seed: must be in"),
    ("noise-turbulence-string", {"type": "noise", "amplitude": 0.1, "frequency": 1,
                                 "turbulence": "yes"}, r"displacement.turbulence: must be true"),
    ("noise-lacunarity-negative", {"type": "noise", "amplitude": 0.1, "frequency": 1,
                                   "lacunarity": -1}, r"displacement.lacunarity: must be > 0"),
    ("noise-gain-nan", {"type": "noise", "amplitude": 0.1, "frequency": 1, "gain": float("nan")},
     r"displacement.gain: must be finite"),
    ("noise-gain-1e300", {"type": "noise", "amplitude": 0.1, "frequency": 1, "octaves": 4,
                          "gain": 1e300}, r"displacement: the (bound|height) on face 0 .*not"),
    ("constant-1e308-x10", {"type": "scale", "factor": 10,
                            "of": {"type": "constant", "value": 1e308}},
     r"displacement: the bound on face 0 .*not a finite"),
    ("noise-amplitude-1e300", {"type": "noise", "amplitude": 1e300, "frequency": 1},
     r"displacement: the shell of face 0 reaches"),
    ("noise-amplitude-1e7", {"type": "noise", "amplitude": 1e7, "frequency": 1},
     r"displacement: the shell of face 0 is .* thick, more than 1e\+06 x the mesh's size"),
    ("sphere-radius-1e200", {"type": "sphere", "radius": 1e200},
     r"displacement: the (bound on|shell of) face 0"),
    ("texture-image-1d", {"type": "texture", "image": [1.0, 2.0]},
     r"displacement.image: expected a 2-D"),
    ("texture-image-nan", {"type": "texture", "image": [[0.0, float("nan")]]},
     r"displacement.image: texel \[0, 1\]"),
    ("texture-image-empty", {"type": "texture", "image": [[]]}, r"displacement.image: expected a 2-D"),
    ("texture-image-bool", {"type": "texture", "image": [[True, False], [False, True]]},
     r"displacement.image: must be a real numeric image, got booleans"),
    ("texture-image-strings", {"type": "texture", "image": [["a", "b"]]},
     r"displacement.image: not a numeric"),
    ("texture-wrap-bogus", {"type": "texture", "image": [[0.0]], "wrap": "mirror"},
     r"displacement.wrap: must be one of"),
    ("texture-scale-3", {"type": "texture", "image": [[0.0]], "scale": [1, 2, 3]},
     r"displacement.scale: must be a number or \[su, sv\]"),
    ("texture-scale-0", {"type": "texture", "image": [[0.0]], "scale": 0},
     r"displacement.scale: must be > 0"),
]
for name, spec, msg in SPECS:
    uv = ", uv=np.full((12, 2), 0.5)" if isinstance(spec, dict) and spec.get("type") == "texture" else ""
    add(C(f"spec-{name}", f"scene(displacement={spec!r}{uv})", msg))

# -- method parameters --------------------------------------------------------------------------
LEVELS = [("0", r"N: must be an integer in \[1, 32767\], got 0"), ("-3", r"N: must be an integer"),
          ("2.5", r"N: must be an integer"), ("4.0", r"N: must be an integer .*got the float"),
          ("'8'", r"N: must be an integer"), ("True", r"N: must be an integer"),
          ("None", r"N: must be an integer"), ("4j", r"N: must be an integer"),
          ("2**31", r"N: must be an integer in \[1, 32767\], got 2147483648"),
          ("32768", r"N: must be an integer in \[1, 32767\]"),
          ("np.int64(2**40)", r"N: must be an integer in \[1, 32767\]")]
# The native Embree methods where the system Embree 3 is installed (tests/test_embree_native.py
# reports them skipped elsewhere).
NATIVE_EMBREE = tuple(m for m in ("embree", "embreegrid", "embreesubdiv")
                      if not registry.unavailable_reason(m))
for meth in ("direct", "march", "pretess", *NATIVE_EMBREE):
    for val, msg in LEVELS:
        add(C(f"{meth}-N={val}", f"db.method('{meth}', N={val})", msg))
    add(C(f"{meth}-prepare-None", f"db.method('{meth}', N=2).prepare(None)",
          rf"{meth}.prepare: scene must be a dispbench Scene .*got NoneType"))
PER_FACE = [
    ("2**32+3", "mod(np.full(20, 4, np.int64), 5, 2**32 + 3)", r"N\[5\] = 4294967299 exceeds the largest level 32767"),
    ("2**31", "mod(np.full(20, 4, np.int64), 2, 2**31)", r"N\[2\] = 2147483648 exceeds"),
    ("uint64-max", "mod(np.full(20, 4, np.uint64), 9, 2**64 - 1)", r"N\[9\] = 18446744073709551615 exceeds"),
    ("zero", "mod(np.full(20, 4), 2, 0)", r"N\[2\] = 0 is below the smallest level 1"),
    ("negative", "mod(np.full(20, 4), 3, -7)", r"N\[3\] = -7 is below"),
    ("fraction", "mod(np.full(20, 4.0), 4, 2.5)", r"N\[4\] = .*2.5 is not an integer level"),
    ("nan", "mod(np.full(20, 4.0), 6, np.nan)", r"N\[6\] = .*nan is not an integer level"),
    ("strings", "np.full(20, '4')", r"N: .*strings"),
    ("object", "np.full(20, 4, dtype=object)", r"N: .*objects"),
    ("complex", "np.full(20, 4 + 0j)", r"N: .*complex"),
    ("bool", "np.full(20, True)", r"N: .*booleans"),
    ("2-D", "np.full((20, 1), 4)", r"N: expected shape \(n\)"),
]
for name, arr, msg in PER_FACE:
    add(C(f"per-face-N-{name}", f"db.method('direct', N={arr})", msg))
add(C("per-face-N-wrong-length", "db.method('direct', N=np.full(7, 4)).prepare(ICO)",
      r"N: per-face levels need shape \(20,\)"))
add(C("per-face-N-correct", "m = db.method('direct', N=np.arange(1, 21), threads=1); m.prepare(ICO); "
      "o, d = centre_rays(500); assert m.trace(o, d).hit.all()", OK))
for val, msg in (("-1", r"threads: must be an integer in \[0, 1024\]"), ("1.5", r"threads: must be"),
                 ("'2'", r"threads: must be"), ("10**6", r"threads: must be an integer in \[0, 1024\]"),
                 ("True", r"threads: must be"), ("None", r"threads: must be")):
    add(C(f"threads={val}", f"db.method('direct', N=2, threads={val})", msg))
add(C("unknown-parameter", "db.method('direct', N=4, colour='red')", r"unknown parameter\(s\) \['colour'\]"))
add(C("unknown-method", "db.method('nonesuch')", r"unknown method 'nonesuch'"))
add(C("unknown-scene", "db.scene('nonesuch')", r"unknown scene 'nonesuch'"))
add(C("unknown-scene-param", "db.scene('icosphere', wobble=3)", r"scene 'icosphere': .*wobble"))
add(C("prepare-a-string", "db.method('direct', N=2).prepare('icosphere')",
      r"direct.prepare: scene must be a dispbench Scene .*got str"))
add(C("trace-before-prepare", "db.method('direct', N=4).trace(np.zeros((1, 3)), np.ones((1, 3)))",
      r"prepare\(scene\) before trace", exc="RuntimeError"))
for val, msg in (("0", r"step: must be a finite float > 0"), ("-1.0", r"step: must be a finite"),
                 ("float('nan')", r"step: must be a finite"), ("float('inf')", r"step: must be a finite"),
                 ("'0.1'", r"step: must be a float > 0"), ("True", r"step: must be a float")):
    add(C(f"march-step={val}", f"db.method('march', N=4, step={val})", msg))
add(C("march-step-1e-10", "db.method('march', N=4, step=1e-10, threads=1).prepare(ICO)",
      r"step: 1e-10 is below 1e-09 of the scene's size", sub=True))
for val, msg in (("-1", r"refine: must be in \[0, "), ("2.5", r"refine: must be an integer"),
                 ("'8'", r"refine: must be an integer")):
    add(C(f"march-refine={val}", f"db.method('march', N=4, refine={val})", msg))
add(C("march-jitter-string", "db.method('march', N=4, jitter='yes')", r"jitter: must be a bool"))
add(C("march-seed-negative", "db.method('march', N=4, seed=-1)", r"seed: must be in"))
add(C("pretess-oversize", "m = db.method('pretess', N=32767, threads=1); m.prepare(db.scene('pottery'))",
      r"pretess: .* micro-triangles \(welded, with Embree's BVH\) needs an estimated", exc="MemoryError"))

# -- rays ---------------------------------------------------------------------------------------
for fld in ("origins", "directions"):
    for bad in ("np.nan", "np.inf", "-np.inf"):
        add(C(f"rays-{fld}-{bad}", f"""
            o, d = np.zeros((6, 3)), np.tile([1.0, 0.0, 0.0], (6, 1))
            {fld[0]} = mod({fld[0]}, (4, 0), {bad})
            prepared().trace(o, d)""", rf"{fld}\[4\] is not finite"))
    add(C(f"rays-{fld}-complex", f"o, d = centre_rays(4); prepared().trace({'o + 0j, d' if fld == 'origins' else 'o, d + 0j'})",
          rf"{fld}: .*complex"))
    add(C(f"rays-{fld}-strings", f"o, d = centre_rays(4); prepared().trace({'o.astype(str), d' if fld == 'origins' else 'o, d.astype(str)'})",
          rf"{fld}: .*strings"))
    add(C(f"rays-{fld}-object", f"o, d = centre_rays(4); prepared().trace({'o.astype(object), d' if fld == 'origins' else 'o, d.astype(object)'})",
          rf"{fld}: .*objects"))
add(C("rays-origins-none", "prepared().trace(None, np.ones((3, 3)))", r"origins: required"))
add(C("rays-directions-none", "prepared().trace(np.zeros((3, 3)))", r"directions: required"))
add(C("rays-zero-direction", "o, d = centre_rays(5); d[2] = 0; prepared().trace(o, d)",
      r"directions\[2\] has zero length"))
add(C("rays-direction-1e-170", "o, d = centre_rays(5); d[3] *= 1e-170; prepared().trace(o, d)",
      r"directions\[3\] = .*outside \[1e-100, 1e\+100\]"))
add(C("rays-direction-1e150", "o, d = centre_rays(5); d[1] *= 1e150; prepared().trace(o, d)",
      r"directions\[1\] = .*outside"))
add(C("rays-origin-1e200", "o, d = centre_rays(5); o[2] = 1e200; prepared().trace(o, d)",
      r"origins\[2\] = .* exceeds 1e\+100"))
add(C("rays-shape-mismatch", "prepared().trace(np.zeros((5, 3)), np.ones((4, 3)))",
      r"directions: expected shape \(5, 3\)"))
add(C("rays-origins-shape", "prepared().trace(np.zeros((5, 2)), np.ones((5, 2)))",
      r"origins: expected shape \(n, 3\)"))
add(C("rays-tmin>tmax", "prepared().trace(np.zeros((3, 3)), np.ones((3, 3)), t_min=2.0, t_max=1.0)",
      r"t_min > t_max for ray 0"))
add(C("rays-tmax-nan", "prepared().trace(np.zeros((3, 3)), np.ones((3, 3)), t_max=[1.0, np.nan, 1.0])",
      r"t_max\[1\] is NaN"))
add(C("rays-tmin-nan", "prepared().trace(np.zeros((3, 3)), np.ones((3, 3)), t_min=[0, 0, np.nan])",
      r"t_min\[2\] is NaN"))
add(C("rays-tmin-inf", "prepared().trace(np.zeros((3, 3)), np.ones((3, 3)), t_min=np.inf)",
      r"t_min\[0\] is \+inf"))
add(C("rays-tmax-1e200", "prepared().trace(np.zeros((3, 3)), np.ones((3, 3)), t_max=1e200)",
      r"t_max\[0\] = 1e\+200 exceeds"))
add(C("rays-tmin-short", "prepared().trace(np.zeros((3, 3)), np.ones((3, 3)), t_min=[0, 0])",
      r"t_min: expected a scalar or shape \(3,\)"))
add(C("rays-tmax-long", "prepared().trace(np.zeros((3, 3)), np.ones((3, 3)), t_max=np.ones(200000))",
      r"t_max: expected a scalar or shape \(3,\)"))
add(C("rays-tmax-strings", "prepared().trace(np.zeros((3, 3)), np.ones((3, 3)), t_max=['1', '2', '3'])",
      r"t_max: .*strings"))
add(C("rays-tmin-complex", "prepared().trace(np.zeros((3, 3)), np.ones((3, 3)), t_min=0j)",
      r"t_min: .*complex"))
for meth in ("direct", "march"):
    add(C(f"Rays-direct-long-t-{meth}", f"""
        o, d = centre_rays(3)
        r = Rays(o, d, np.zeros(200000), np.full(200000, np.inf))
        prepared('{meth}').trace(r)""", r"t_min: expected a scalar or shape \(3,\)", sub=True))
add(C("Rays-direct-nan-directions", "o, d = centre_rays(3); d[1, 2] = np.nan; Rays(o, d, np.zeros(3), np.ones(3))",
      r"directions\[1\] is not finite"))
add(C("Rays-subset-valid", "o, d = centre_rays(8); r = Rays.make(o, d).subset(np.arange(3)); "
      "assert len(r) == 3 and prepared().trace(r).hit.all()", OK))
# tiny, huge and extreme-but-finite rays: correct answers
for meth in ("direct", "march", "pretess", *NATIVE_EMBREE):
    for scale in ("1e-18", "1e-90", "1e39", "1e90"):
        add(C(f"{meth}-direction-x{scale}", f"""
            o, d = centre_rays(1000, scale={scale})
            h = prepared('{meth}', N=4).trace(o, d)
            assert h.hit.all(), int(h.hit.sum())
            p = o + h.t[:, None] * d
            assert np.abs(np.linalg.norm(p, axis=1) - 1).max() < 0.05""", OK))
# A ray meeting the scene from 1e30 scene sizes away: refused at once (its double t cannot
# resolve the hit; methods/base.py check_ray_reach), never a hang.
add(C("march-origin-1e30-terminates", """
    o = np.array([[1e30, 0.0, 0.0]]); d = np.array([[-1.0, 0.0, 0.0]])
    prepared('march', N=4).trace(o, d)""", r"origins\[0\]: march: .*beyond 2\^34", sub=True))
add(C("direct-origin-1e30-terminates", """
    o = np.array([[1e30, 0.0, 0.0]]); d = np.array([[-1.0, 0.0, 0.0]])
    prepared('direct', N=4).trace(o, d)""", r"origins\[0\]: direct: .*beyond 2\^34", sub=True))
add(C("march-origin-1e10-hits", """
    o = np.array([[1e10, 0.3, 0.2], [0.0, -1e10, 0.1]]); d = -o / np.linalg.norm(o, axis=1)[:, None]
    h = prepared('march', N=16).trace(o, d)
    assert h.hit.all(), h.t""", OK, sub=True))
add(C("march-tiny-step-bounded", """
    m = db.method('march', N=4, step=2e-8 * ICO.size, threads=1); m.prepare(ICO)
    o, d = centre_rays(1)
    h = m.trace(o, d)
    assert h.hit.all() and h.stats['capped'] >= 1, h.stats""", OK, sub=True))

# -- the raw C++ bindings (defence in depth: no Python layer in front) --------------------------
add(C("bind-trace-long-t", """
    m = prepared(); o, d = centre_rays(3)
    m._tracer.trace(o, d, np.zeros(20_000_000), np.full(20_000_000, np.inf), 1)""",
      r"trace: origins and directions need shape", sub=True))
add(C("bind-trace-short-tmax", """
    m = prepared(); o, d = centre_rays(3)
    m._tracer.trace(o, d, np.zeros(3), np.full(2, np.inf), 1)""", r"trace: t_max has 2 entries", sub=True))
add(C("bind-trace-nan-direction", """
    m = prepared('march'); o, d = centre_rays(3); d[1, 0] = np.nan
    m._tracer.trace(o, d, np.zeros(3), np.full(3, np.inf), 1)""", r"trace: directions\[1\] is not finite", sub=True))
add(C("bind-trace-zero-direction", """
    m = prepared(); o, d = centre_rays(3); d[2] = 0
    m._tracer.trace(o, d, np.zeros(3), np.full(3, np.inf), 1)""", r"trace: directions\[2\] has zero length", sub=True))
add(C("bind-trace-nan-t", """
    m = prepared(); o, d = centre_rays(3)
    m._tracer.trace(o, d, np.array([0, np.nan, 0]), np.full(3, np.inf), 1)""", r"trace: ray 1 has an empty or NaN", sub=True))
add(C("bind-trace-threads-1e6", """
    m = prepared(); o, d = centre_rays(3)
    m._tracer.trace(o, d, np.zeros(3), np.full(3, np.inf), 10**6)""", r"threads: must be in \[0, 1024\]", sub=True))
add(C("bind-heights-face-out-of-range", """
    from dispbench.datasets import _displacement
    _displacement.eval_heights(ICO.core, face_ids=np.array([0, 99], np.int32), bary=np.ones((2, 3)) / 3)""",
      r"eval_heights: face_ids\[1\] = 99 is outside \[0, 20\)", sub=True))
add(C("bind-heights-bary-n2", """
    from dispbench.datasets import _displacement
    _displacement.eval_heights(ICO.core, face_ids=np.array([0, 1], np.int32), bary=np.ones((2, 2)) / 3)""",
      r"eval_heights: bary needs shape \(2, 3\)", sub=True))
add(C("bind-tracer-no-levels", "raw_tracer(N=np.zeros(0, np.int32))", r"scene: N needs one level per face", sub=True))
add(C("bind-tracer-level-0", "raw_tracer(N=np.zeros(20, np.int32))", r"scene: N\[0\] = 0 is outside", sub=True))
add(C("bind-tracer-no-bounds", "raw_tracer(h_lo=np.zeros(0), h_hi=np.zeros(0))", r"scene: h_lo and h_hi need one entry per face", sub=True))
add(C("bind-tracer-nan-bound", "raw_tracer(h_lo=np.full(20, np.nan))", r"scene: face 0 has a non-finite", sub=True))
add(C("bind-tracer-face-index", "f = F.copy(); f[3, 1] = 500; raw_tracer(faces=f)", r"scene: faces\[3\] has vertex index 500", sub=True))
add(C("bind-tracer-normals-short", "raw_tracer(normals=NRM[:5].copy())", r"scene: normals need one row per vertex", sub=True))
add(C("bind-tracer-uv-short", "raw_tracer(uv=np.zeros((3, 2)))", r"scene: uv needs shape \(\d+, 3, 2\)", sub=True))
add(C("bind-tracer-kind-bogus", "raw_tracer(kind=np.array([99], np.int32))", r"program: kind\[0\] is not a known type", sub=True))
add(C("bind-tracer-param-off", "raw_tracer(param_off=np.array([10**6], np.int32))", r"program: param_off\[0\] is outside params", sub=True))
add(C("bind-tracer-self-child", """
    p = ICO.program
    raw_tracer(kind=np.array([2], np.int32), param_off=np.zeros(1, np.int32), child_off=np.zeros(1, np.int32),
               child_count=np.ones(1, np.int32), children=np.zeros(1, np.int32))""",
      r"program: node 0 has child 0, not a later node", sub=True))
add(C("bind-tracer-noise-params-short", """
    raw_tracer(kind=np.array([4], np.int32), param_off=np.zeros(1, np.int32), params=np.ones(10))""",
      r"program: node 0 \(noise\) reads past the end of params", sub=True))
add(C("bind-pretess-decode-rows", """
    from dispbench.methods.pretess import _pretess
    core = _pretess.Core(scene=ICO.core, N=np.full(ICO.num_faces, 2, np.int32), keep_points=False)
    f1, f3, d1, n = np.zeros(4, np.float32), np.zeros(12, np.float32), np.zeros(4), 8
    core.decode(6, np.zeros(4, np.int32), f1, f1, f3, f1, d1, d1, np.zeros(n), np.zeros(n),
                np.zeros(n), np.zeros(n, np.int32), np.zeros(2 * n), np.zeros(3 * n),
                np.zeros(n, np.int32), np.zeros(n, np.uint8), True)""",
      r"pretess.decode: rows out of range", sub=True))
# (The BVH's depth bound is tested in C++, tests/cpp/test_core.cpp: a mesh that drives the
# SAH build deep fails Scene's degenerate-face check long before.)


# -- suite files --------------------------------------------------------------------------------
SUITES = [
    ("not-toml", "this is = = not toml", r"suite .*: "),
    ("unknown-top-level", "bogus = 1\n[[sweep]]\n{GOOD}", r"unknown top-level key\(s\) \['bogus'\]"),
    ("no-sweep", "description = 'x'", r"no \[\[sweep\]\] tables"),
    ("sweep-not-tables", "sweep = 3", r"sweep: must be an array of tables"),
    ("sweep-list-of-ints", "sweep = [1, 2]", r"sweep 0: must be a table"),
    ("sweep-unknown-key", "[[sweep]]\nwobble = 1\n{GOOD}", r"sweep 0: unknown key\(s\) \['wobble'\]"),
    ("methods-missing", "[[sweep]]\nscenes = ['icosphere']\nraysets = ['primary']\nthreads = [1]\nN = [2]",
     r"sweep 0: 'methods' must be a non-empty list"),
    ("methods-empty", "[[sweep]]\nmethods = []\nscenes = ['icosphere']\nraysets = ['primary']\nthreads = [1]\nN = [2]",
     r"sweep 0: 'methods' must be a non-empty list"),
    ("method-bad-entry", "[[sweep]]\nmethods = [3]\nscenes = ['icosphere']\nraysets = ['primary']\nthreads = [1]\nN = [2]",
     r"method: expected a name or a table"),
    ("method-extra-key", "[[sweep]]\nmethods = [{{name = 'direct', colour = 1}}]\nscenes = ['icosphere']\n"
     "raysets = ['primary']\nthreads = [1]\nN = [2]", r"method: unknown key\(s\) \['colour'\]"),
    ("params-not-table", "[[sweep]]\nmethods = [{{name = 'direct', params = 3}}]\nscenes = ['icosphere']\n"
     "raysets = ['primary']\nthreads = [1]\nN = [2]", r"method: params must be a table"),
    ("threads-zero", "[[sweep]]\nmethods = ['direct']\nscenes = ['icosphere']\nraysets = ['primary']\nthreads = [0]\nN = [2]",
     r"sweep 0: threads must be integers >= 1"),
    ("threads-string", "[[sweep]]\nmethods = ['direct']\nscenes = ['icosphere']\nraysets = ['primary']\nthreads = ['2']\nN = [2]",
     r"sweep 0: threads must be integers"),
    ("N-zero", "[[sweep]]\nmethods = ['direct']\nscenes = ['icosphere']\nraysets = ['primary']\nthreads = [1]\nN = [0]",
     r"sweep 0: N values must be integers in \[1, 32767\]"),
    ("N-huge", "[[sweep]]\nmethods = ['direct']\nscenes = ['icosphere']\nraysets = ['primary']\nthreads = [1]\nN = [4294967299]",
     r"sweep 0: N values must be integers in \[1, 32767\]"),
    ("N-float", "[[sweep]]\nmethods = ['direct']\nscenes = ['icosphere']\nraysets = ['primary']\nthreads = [1]\nN = [2.5]",
     r"sweep 0: N values must be integers"),
    ("repeats-negative", "[defaults]\nrepeats = -1\n[[sweep]]\n{GOOD}", r"defaults.repeats: must be an integer in \[1, "),
    ("repeats-string", "[defaults]\nrepeats = '5'\n[[sweep]]\n{GOOD}", r"defaults.repeats: must be an integer"),
    ("warmup-negative", "[[sweep]]\nwarmup = -2\n{GOOD}", r"sweep 0: warmup: must be an integer in \[0, "),
    ("time-limit-nan", "[defaults]\ntime_limit_s = nan\n[[sweep]]\n{GOOD}", r"defaults.time_limit_s: must be finite"),
    ("time-limit-zero", "[[sweep]]\ntime_limit_s = 0\n{GOOD}", r"sweep 0: time_limit_s: must be > 0"),
    ("memory-negative", "[defaults]\nmemory_limit_gb = -1\n[[sweep]]\n{GOOD}", r"defaults.memory_limit_gb: must be >= 0"),
    ("defaults-unknown", "[defaults]\nwobble = 1\n[[sweep]]\n{GOOD}", r"defaults: unknown key\(s\) \['wobble'\]"),
    ("defaults-not-table", "defaults = 3\n[[sweep]]\n{GOOD}", r"defaults: must be a table"),
    ("rays-not-table", "[defaults]\nrays = 3\n[[sweep]]\n{GOOD}", r"defaults.rays: must be a table"),
    ("rays-entry-not-table", "[defaults.rays]\nprimary = 3\n[[sweep]]\n{GOOD}", r"defaults.rays.primary: must be a table"),
    ("scene-reference-not-table", "scene_reference = 3\n[[sweep]]\n{GOOD}", r"scene_reference: must be a table"),
    ("description-not-string", "description = 3\n[[sweep]]\n{GOOD}", r"description: must be a string"),
    ("no-such-file", None, r"suite: no such file"),
]
for name, text, msg in SUITES:
    if text is None:
        code = "from dispbench.harness.suite import load_suite; load_suite('/nonexistent/x.toml')"
    else:
        code = f"suite({text!r}.replace('{{GOOD}}', GOOD_SWEEP).replace('{{{{', '{{').replace('}}}}', '}}'))"
    add(C(f"suite-{name}", code, msg))
add(C("suite-good-loads", "s = suite('[[sweep]]\\n' + GOOD_SWEEP); assert len(s.jobs) == 1", OK))

# -- issue 21: silently accepted nonsense, errors that did not name the field -------------------
add(C("trace-Rays-with-t-bounds", "o, d = centre_rays(4); prepared().trace(Rays.make(o, d), t_min=5, t_max=6)",
      r"t_min, t_max: a Rays carries its own directions and t range"))
add(C("trace-Rays-with-directions", "o, d = centre_rays(4); prepared().trace(Rays.make(o, d), d)",
      r"directions: a Rays carries its own"))
add(C("png-1bit-as-0-and-1", """
    from PIL import Image
    from dispbench.datasets.images import load_height_image
    p = write("", ".png")
    Image.fromarray(np.array([[True, False, True], [False, False, True]])).convert("1").save(p)
    img = load_height_image(p)
    assert sorted(np.unique(img).tolist()) == [0.0, 1.0], np.unique(img)
    assert img.tolist() == [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]  # row 0 at the bottom""", OK))
add(C("scene-mesh-path-empty", "db.scene('mesh', path='')", r"scene 'mesh': path: must be a non-empty file path, got ''"))
add(C("scene-mesh-path-number", "db.scene('mesh', path=3)", r"scene 'mesh': path: must be a non-empty file path, got 3"))
add(C("scene-mesh-displacement-string", "db.scene('mesh', displacement='sphere')", r"scene 'mesh': displacement: must be a table"))
add(C("scene-icosphere-radius-string", "db.scene('icosphere', radius='2')", r"scene 'icosphere': radius: must be a number, got '2'"))
add(C("scene-icosphere-radius-nan", "db.scene('icosphere', radius=nan)", r"scene 'icosphere': radius: must be finite"))
add(C("scene-icosphere-radius-negative", "db.scene('icosphere', radius=-1)", r"scene 'icosphere': radius: must be a number in \(0, 1e\+100\], got -1"))
add(C("scene-icosphere-subdivisions-1e9", "db.scene('icosphere', subdivisions=1e9)",
      r"scene 'icosphere': subdivisions: must be an integer in \[0, 8\], got the float 1000000000.0"))
add(C("scene-icosphere-subdivisions-10**9", "db.scene('icosphere', subdivisions=10**9)",
      r"scene 'icosphere': subdivisions: must be an integer in \[0, 8\], got 1000000000"))
add(C("scene-icosphere-subdivisions-bool", "db.scene('icosphere', subdivisions=True)", r"scene 'icosphere': subdivisions: must be an integer"))
add(C("scene-icosphere-unknown-lists-known", "db.scene('icosphere', wobble=3)",
      r"scene 'icosphere': unknown parameter\(s\) \['wobble'\]; known: subdivisions, radius"))
add(C("scene-bumpy-octaves-0", "db.scene('bumpy', octaves=0)", r"scene 'bumpy': octaves: must be an integer in \[1, 24\]"))
add(C("scene-bumpy-seed-negative", "db.scene('bumpy', seed=-1)", r"scene 'bumpy': seed: must be an integer in \[0, "))
add(C("scene-pottery-smooth-string", "db.scene('pottery', smooth='yes')", r"scene 'pottery': smooth: must be true or false, got 'yes'"))
add(C("scene-terrain-cells-1e6", "db.scene('terrain', cells=10**6)", r"scene 'terrain': cells: must be an integer in \[2, 1024\]"))
add(C("scene-terrain-fov-180", "db.scene('terrain', cells=4, fov_deg=180)", r"scene 'terrain': fov_deg: must be a number in \(0, 180\)"))
add(C("scene-texture-plane-texels-huge", "db.scene('texture-plane', texels=10**6)", r"scene 'texture-plane': texels: must be an integer in \[4, 4096\]"))
add(C("scene-bunny-path-empty", "db.scene('bunny', path='')", r"scene 'bunny': path: must be a non-empty file path"))
add(C("scene-name-not-string", "scene(name=123)", r"name: must be a string, got 123"))
add(C("rays-primary-width-2.5", "db.rays('primary', ICO, width=2.5, height=2)", r"ray set 'primary': width: must be an integer in \[1, 16384\], got 2.5"))
add(C("rays-primary-width-string", "db.rays('primary', ICO, width='64')", r"ray set 'primary': width: must be an integer in \[1, 16384\], got '64'"))
add(C("rays-primary-height-0", "db.rays('primary', ICO, height=0)", r"ray set 'primary': height: must be an integer in \[1, "))
add(C("rays-primary-too-many", "db.rays('primary', ICO, width=16384, height=16384)", r"ray set 'primary': width x height = 16384x16384 is more than"))
add(C("rays-primary-order-bogus", "db.rays('primary', ICO, order='spiral')", r"ray set 'primary': order: must be one of given, tiles, shuffled"))
add(C("rays-grazing-angle-1000", "db.rays('grazing', ICO, count=10, max_angle_deg=1000)",
      r"ray set 'grazing': max_angle_deg: must be a number in \[0, 90\]"))
add(C("rays-ao-per-point-0", "h = prepared().trace(*centre_rays(8)); db.rays('ao', ICO, points=h.points(Rays.make(*centre_rays(8))), normals=h.normal, per_point=0)",
      r"ray set 'ao': per_point: must be an integer in \[1, 1024\], got 0"))
add(C("rays-ao-max-distance-negative", "h = prepared().trace(*centre_rays(8)); db.rays('ao', ICO, points=h.points(Rays.make(*centre_rays(8))), normals=h.normal, max_distance=-1)",
      r"ray set 'ao': max_distance: must be a number in \[0, "))
add(C("rays-shadow-offset-2", "h = prepared().trace(*centre_rays(8)); db.rays('shadow', ICO, points=h.points(Rays.make(*centre_rays(8))), normals=h.normal, offset=2)",
      r"ray set 'shadow': offset: must be a number in \[0, 1\) \(a fraction of the scene size\), got 2"))
add(C("rays-shadow-light-short", "h = prepared().trace(*centre_rays(8)); db.rays('shadow', ICO, points=h.points(Rays.make(*centre_rays(8))), normals=h.normal, light=[1, 2])",
      r"ray set 'shadow': light: expected three coordinates"))
add(C("rays-shadow-no-light", "s = scene(); db.rays('shadow', s, points=np.ones((2, 3)), normals=np.ones((2, 3)))",
      r"ray set 'shadow': scene 'custom' has no meta\['light'\]"))
add(C("rays-random-count-2.5", "db.rays('random', ICO, count=2.5)", r"ray set 'random': count: must be an integer in \[1, 50000000\], got 2.5"))
add(C("rays-random-count-negative", "db.rays('random', ICO, count=-5)", r"ray set 'random': count: must be an integer in \[1, "))
add(C("rays-random-count-1e12", "db.rays('random', ICO, count=10**12)", r"ray set 'random': count: must be an integer in \[1, 50000000\]"))
add(C("rays-random-seed-negative", "db.rays('random', ICO, count=4, seed=-1)", r"ray set 'random': seed: must be an integer in \[0, "))
add(C("rays-random-seed-string", "db.rays('random', ICO, count=4, seed='1')", r"ray set 'random': seed: must be an integer"))
add(C("rays-random-unknown-keyword", "db.rays('random', ICO, cuont=4)",
      r"ray set 'random': unknown parameter\(s\) \['cuont'\]; known: count, seed, order, order_seed"))
add(C("rays-inside-count-0", "db.rays('inside', ICO, count=0)", r"ray set 'inside': count: must be an integer in \[1, "))
add(C("rays-unknown-set", "db.rays('sideways', ICO)", r"unknown ray set 'sideways'"))
add(C("from-trimesh-name-123", "import trimesh; Scene.from_trimesh(trimesh.creation.box(), name=123)", r"name: must be a string, got 123"))
add(C("from-trimesh-nan-vertex", "import trimesh; m = trimesh.Trimesh(mod(V, (5, 1), nan), F, process=False); Scene.from_trimesh(m)",
      r"mesh.vertices\[5\] is not finite"))
add(C("from-trimesh-1e200", "import trimesh; Scene.from_trimesh(trimesh.Trimesh(V * 1e200, F, process=False))",
      r"mesh.vertices\[0\] = .* exceeds 1e\+100"))
add(C("from-trimesh-empty", "import trimesh; Scene.from_trimesh(trimesh.Trimesh())", r"mesh: has no faces"))
add(C("from-trimesh-not-a-mesh", "Scene.from_trimesh(V)", r"mesh: expected a trimesh.Trimesh, got ndarray"))
add(C("from-trimesh-ok", "import trimesh; s = Scene.from_trimesh(trimesh.creation.icosphere(1), name='ball'); "
      "assert s.name == 'ball' and s.meta['closed'] and 'inside_point' in s.meta", OK))
add(C("to-pandas-other-length", "h = prepared().trace(*centre_rays(64)); h.to_pandas(Rays.make(*centre_rays(3)))",
      r"rays: 3 rays for 64 hits"))
add(C("camera-fov-0", "db.Camera((0, -3, 0), (0, 0, 0), fov_deg=0)", r"camera.fov_deg: must be in \(0, 180\)"))
add(C("camera-eye-strings", "db.Camera(('0', '1', '2'), (0, 0, 0))", r"camera.eye: .*strings"))
add(C("camera-target-nan", "db.Camera((0, -3, 0), (0, nan, 0))", r"camera.target: \[0.0, nan, 0.0\] is not finite"))
add(C("camera-eye-two", "db.Camera((0, -3), (0, 0, 0))", r"camera.eye: expected three coordinates"))
add(C("camera-up-zero", "db.Camera((0, -3, 0), (0, 0, 0), up=(0, 0, 0))", r"camera.up: has zero length"))
add(C("camera-fit-sphere", """
    c = db.Camera.fit_sphere([1, 2, 3], 2.0, [0, 1, 0], fov_deg=60, aspect=0.5)
    d = np.linalg.norm(np.subtract(c.eye, [1, 2, 3]))
    half_h = np.arctan(np.tan(np.radians(30)) * 0.5)  # the narrower (horizontal) half-angle
    assert abs(d - 2.0 / np.sin(half_h)) < 1e-9 * d""", OK))
add(C("atomic-write-mode-umask", """
    from dispbench.datasets.atomic import write_text_atomic
    d = tempfile.mkdtemp(); old = os.umask(0o027)
    try:
        write_text_atomic(os.path.join(d, "runs.csv"), "x")
    finally:
        os.umask(old)
    assert os.stat(os.path.join(d, "runs.csv")).st_mode & 0o777 == 0o640""", OK))
for name, text, msg in (
    ("rays-count-negative", "[defaults.rays.random]\ncount = -1\n[[sweep]]\nmethods = ['direct']\nscenes = ['icosphere']\nraysets = ['random']\nthreads = [1]\nN = [2]",
     r"sweep 0: rays.random: count: must be an integer in \[1, 50000000\], got -1"),
    ("rays-count-float", "[[sweep]]\nrays = {{random = {{count = 2.5}}}}\nmethods = ['direct']\nscenes = ['icosphere']\nraysets = ['random']\nthreads = [1]\nN = [2]",
     r"sweep 0: rays.random: count: must be an integer"),
    ("rays-seed-string", "[defaults.rays.inside]\nseed = 'x'\n[[sweep]]\n{GOOD}", r"sweep 0: rays.inside: seed: must be an integer"),
    ("rays-unknown-keyword", "[defaults.rays.primary]\nwidht = 8\n[[sweep]]\n{GOOD}",
     r"sweep 0: rays.primary: unknown parameter\(s\) \['widht'\]; known: width, height, order, order_seed"),
    ("rayset-inline-param", "[[sweep]]\nmethods = ['direct']\nscenes = ['icosphere']\nraysets = [{{name = 'grazing', params = {{max_angle_deg = 1000}}}}]\nthreads = [1]\nN = [2]",
     r"sweep 0: ray set 'grazing': max_angle_deg: must be a number in \[0, 90\]"),
    ("rayset-derived-primary", "[[sweep]]\nmethods = ['direct']\nscenes = ['icosphere']\nraysets = [{{name = 'ao', params = {{primary = {{width = 0}}}}}}]\nthreads = [1]\nN = [2]",
     r"sweep 0: ray set 'ao': primary: width: must be an integer in \[1, "),
    ("rayset-unknown", "[[sweep]]\nmethods = ['direct']\nscenes = ['icosphere']\nraysets = ['sideways']\nthreads = [1]\nN = [2]",
     r"sweep 0: unknown ray set 'sideways'"),
    ("scene-unknown", "[[sweep]]\nmethods = ['direct']\nscenes = ['teapot']\nraysets = ['primary']\nthreads = [1]\nN = [2]",
     r"sweep 0: unknown scene 'teapot'"),
    ("scene-param-type", "[[sweep]]\nmethods = ['direct']\nscenes = [{{name = 'icosphere', params = {{radius = '2'}}}}]\nraysets = ['primary']\nthreads = [1]\nN = [2]",
     r"sweep 0: scene 'icosphere': radius: must be a number, got '2'"),
    ("scene-param-unknown", "[[sweep]]\nmethods = ['direct']\nscenes = [{{name = 'icosphere', params = {{colour = 1}}}}]\nraysets = ['primary']\nthreads = [1]\nN = [2]",
     r"sweep 0: scene 'icosphere': unknown parameter\(s\) \['colour'\]; known: subdivisions, radius"),
    ("method-param-unknown", "[[sweep]]\nmethods = [{{name = 'direct', params = {{colour = 1}}}}]\nscenes = ['icosphere']\nraysets = ['primary']\nthreads = [1]\nN = [2]",
     r"sweep 0: method 'direct': direct: unknown parameter\(s\) \['colour'\]"),
    ("method-param-bad-value", "[[sweep]]\nmethods = [{{name = 'march', params = {{step = -1.0}}}}]\nscenes = ['icosphere']\nraysets = ['primary']\nthreads = [1]\nN = [2]",
     r"sweep 0: method 'march': .*step: must be a finite"),
):
    add(C(f"suite-{name}", f"suite({text!r}.replace('{{GOOD}}', GOOD_SWEEP).replace('{{{{', '{{').replace('}}}}', '}}'))", msg))
add(C("suite-binary-file", "from dispbench.harness.suite import load_suite; p = write('', '.toml'); open(p, 'wb').write(b'\\x89PNG\\r\\n\\x1a\\n\\x00\\xff'); load_suite(p)",
      r"suite /.*\.toml: not a UTF-8 text file \(byte 0x89 at offset 0\)"))
add(C("cli-trace-out-in-the-way", "p = write('x', '.txt'); cli('trace', '--N', '2', '--size', '4x4', '--out', p + '/sub/h.npz')",
      r"exit 1: dispbench: error: '/.*\.txt/sub': Not a directory"))

# -- CLI arguments ------------------------------------------------------------------------------
CLIS = [
    ("trace-N-0", ("trace", "--N", "0", "--size", "4x4"), r"exit 2: .*N: must be an integer in \[1, "),
    ("trace-N-text", ("trace", "--N", "abc"), r"exit 2: .*--N"),
    ("trace-width-0", ("trace", "--N", "2", "--size", "0x4"), r"exit 2: .*--size: both sides"),
    ("trace-height-negative", ("trace", "--N", "2", "--size", "4x-3"), r"exit 2: .*--size"),
    ("trace-size-text", ("trace", "--N", "2", "--size", "big"), r"exit 2: .*--size: expected WxH"),
    ("trace-threads-negative", ("trace", "--N", "2", "--threads", "-1", "--size", "4x4"),
     r"exit 2: .*threads: must be an integer"),
    ("trace-unknown-method", ("trace", "--method", "nonesuch"), r"exit 2: .*unknown method 'nonesuch'"),
    ("trace-unknown-scene", ("trace", "--scene", "nonesuch"), r"exit 2: .*unknown scene 'nonesuch'"),
    ("trace-scene-param-bad", ("trace", "--scene-param", "novalue"), r"exit 2: .*--scene-param 'novalue': expected KEY=VALUE"),
    ("trace-scene-param-unknown", ("trace", "--scene-param", "wobble=1"),
     r"exit 2: .*scene 'icosphere': unknown parameter\(s\) \['wobble'\]; known: subdivisions, radius"),
    ("trace-scene-param-nan", ("trace", "--scene-param", "radius=nan"), r"exit 2: .*scene 'icosphere': radius: must be a number, got 'nan'"),
    ("trace-scene-param-NaN", ("trace", "--scene-param", "radius=NaN"), r"exit 2: .*scene 'icosphere': radius: must be finite"),
    ("trace-scene-param-brace", ("trace", "--scene-param", "radius={bad"), r"exit 2: .*scene 'icosphere': radius: must be a number, got '\{bad'"),
    ("trace-scene-param-string", ("trace", "--scene-param", "subdivisions=\"2\""), r"exit 2: .*scene 'icosphere': subdivisions: must be an integer in \[0, 8\], got '2'"),
    ("trace-plugin-missing", ("trace", "--plugin", "/nonexistent/plugin.py"), r"exit 2: .*--plugin '/nonexistent/plugin.py': no such file"),
    ("list-plugin-missing-module", ("list", "--plugin", "no_such_module_xyz"), r"exit 2: .*--plugin 'no_such_module_xyz': no module named"),
    ("render-eye-short", ("render", "--eye", "1,2"), r"exit 2: .*--eye: expected X,Y,Z"),
    ("render-eye-nan", ("render", "--eye", "nan,0,1"), r"exit 2: .*--eye: expected X,Y,Z \(three finite"),
    ("render-fov-200", ("render", "--fov", "200", "--size", "4x4"), r"exit 2: .*camera.fov_deg: must be in \(0, 180\)"),
    ("render-up-parallel", ("render", "--eye", "0,0,3", "--target", "0,0,0", "--size", "4x4"),
     r"exit 2: .*camera.up: .* is parallel to the view direction"),
    ("render-eye-is-target", ("render", "--eye", "0,0,0", "--target", "0,0,0", "--size", "4x4"),
     r"exit 2: .*camera: eye and target are the same point"),
    ("leaks-rays-0", ("leaks", "--rays", "0"), r"exit 2: .*--rays: expected an integer >= 1, got 0"),
    ("leaks-rays-negative", ("leaks", "--rays", "-1"), r"exit 2: .*--rays: expected an integer >= 1, got -1"),
    ("leaks-rays-text", ("leaks", "--rays", "many"), r"exit 2: .*--rays: expected an integer"),
    ("leaks-threads-negative", ("leaks", "--threads", "-2"), r"exit 2: .*--threads: expected an integer >= 0"),
    ("leaks-N-0", ("leaks", "--N", "0", "--rays", "10"), r"exit 2: .*--N: must be an integer in \[1, 32767\], got 0"),
    ("leaks-N-text", ("leaks", "--N", "lots"), r"exit 2: .*--N: an integer level or 'random'"),
    ("leaks-unknown-method", ("leaks", "--method", "nonesuch", "--rays", "10"), r"exit 2: .*unknown method 'nonesuch'"),
    ("leaks-open-scene", ("leaks", "--scene", "texture-plane", "--N", "1", "--method", "direct", "--rays", "10", "--results", "/nonexistent/never-written"),
     r"exit 2: .*--scene 'texture-plane': the leak benchmark needs a closed scene .* is open"),
    ("render-mode-bogus", ("render", "--mode", "bogus"), r"exit 2: .*--mode"),
    ("render-N-text", ("render", "--N", "lots"), r"exit 2: .*--N: an integer or 'adaptive'"),
    ("bench-unknown-suite", ("bench", "--suite", "nonesuch", "--dry-run"), r"exit 2: .*unknown suite 'nonesuch'"),
    ("bench-time-limit-negative", ("bench", "--suite", "quick", "--time-limit", "-5", "--dry-run"),
     r"exit 2: .*time_limit_s: must be > 0"),
    ("bench-repeats-zero", ("bench", "--suite", "quick", "--repeats", "0", "--dry-run"),
     r"exit 2: .*repeats: must be an integer in \[1, "),
    ("bench-executor-bogus", ("bench", "--executor", "bogus"), r"exit 2: .*--executor"),
    ("bench-threads-text", ("bench", "--suite", "quick", "--threads", "x", "--dry-run"), r"exit 2: .*threads"),
]
for name, argv, msg in CLIS:
    add(C(f"cli-{name}", f"cli(*{argv!r})", msg))


# -- running the cases --------------------------------------------------------------------------
def _check(case: Case, exc: BaseException | None) -> None:
    if case.match is None:
        assert exc is None, f"{case.id}: expected success, got {type(exc).__name__}: {exc}"
        return
    assert exc is not None, f"{case.id}: accepted silently, expected {case.exc}"
    assert type(exc).__name__ == case.exc or case.exc in [c.__name__ for c in type(exc).__mro__], (
        f"{case.id}: expected {case.exc}, got {type(exc).__name__}: {exc}")
    assert re.search(case.match, str(exc)), f"{case.id}: message {str(exc)!r} !~ {case.match!r}"


_NS: dict[str, object] = {}


def _namespace() -> dict[str, object]:
    if not _NS:
        exec(PRELUDE, _NS)
    return _NS


class SubprocessError(Exception):
    """An exception raised in a case's subprocess, by name and message."""

    def __init__(self, name: str, mro: list[str], msg: str) -> None:
        super().__init__(msg)
        self.name, self.mro = name, mro


# The subprocess cases in one fresh interpreter (each in its own copy of the prelude's
# namespace), a START and a RESULT line per case: a crash or a hang ends the interpreter and
# is the outcome of the case it had started, and a new interpreter takes up at the next case.
# One interpreter start (about a second: numpy, dispbench, the icosphere) instead of one per
# case.
BATCH_RUNNER = r'''
import json, sys
data = json.loads(sys.stdin.read())
base = {"__name__": "__case__"}
exec(data["prelude"], base)
for cid, code in data["cases"]:
    ns = dict(base)
    print("START " + cid, flush=True)
    try:
        exec(code, ns)
    except BaseException as e:
        out = {"exc": type(e).__name__, "mro": [c.__name__ for c in type(e).__mro__],
               "msg": str(e)}
    else:
        out = {"exc": None}
    print("RESULT " + json.dumps({"id": cid, **out}), flush=True)
'''


def run_batch(cases: list[Case], timeout_per_case: float = 60, prelude: str = PRELUDE
              ) -> dict[str, tuple[str, SubprocessError | None]]:
    """Outcomes of ``cases`` by id ("ok", an exception's name with the exception, or "crash
    ..." / "hang ..."), run in as few fresh interpreters as a crash or hang allows (each
    after ``prelude``)."""
    import json

    outcomes: dict[str, tuple[str, SubprocessError | None]] = {}
    todo = list(cases)
    while todo:
        payload = json.dumps({"prelude": prelude, "cases": [(c.id, c.code) for c in todo]})
        limit = timeout_per_case * (1 + len(todo))  # the start, then each case
        try:
            p = subprocess.run([sys.executable, "-c", BATCH_RUNNER], input=payload,
                               capture_output=True, text=True, timeout=limit)
            stdout, code, tail = p.stdout, p.returncode, p.stderr.strip().splitlines()[-1:]
        except subprocess.TimeoutExpired as e:
            out = e.stdout or b""
            stdout = out.decode() if isinstance(out, bytes) else out
            code, tail = None, []
        started = None
        for ln in stdout.splitlines():
            if ln.startswith("START "):
                started = ln[6:]
            elif ln.startswith("RESULT "):
                r = json.loads(ln[7:])
                outcomes[r["id"]] = ("ok", None) if r["exc"] is None else (
                    r["exc"], SubprocessError(r["exc"], r["mro"], r["msg"]))
                started = None
        if started is None and not any(c.id not in outcomes for c in todo):
            break
        # The interpreter ended inside ``started`` (or before the first case).
        culprit = started if started is not None else todo[0].id
        if code is None:
            outcomes[culprit] = (f"hang (> {limit:g} s for the batch)", None)
        elif code < 0:
            outcomes[culprit] = (f"crash (signal {-code})", None)
        else:
            outcomes[culprit] = (f"crash (exit {code}: {tail})", None)
        todo = [c for c in todo if c.id not in outcomes]
    return outcomes


@functools.cache
def _sub_outcomes() -> dict[str, tuple[str, SubprocessError | None]]:
    return run_batch([c for c in CASES if c.sub])


def _check_sub(case: Case, exc: SubprocessError | None, outcome: str) -> None:
    if outcome.startswith(("hang", "crash")):
        pytest.fail(f"{case.id}: {outcome}")
    if case.match is None:
        assert exc is None, f"{case.id}: expected success, got {outcome}: {exc}"
        return
    assert exc is not None, f"{case.id}: accepted silently, expected {case.exc}"
    assert case.exc in exc.mro, f"{case.id}: expected {case.exc}, got {outcome}: {exc}"
    assert re.search(case.match, str(exc)), f"{case.id}: message {str(exc)!r} !~ {case.match!r}"


def test_at_least_150_cases():
    assert len(CASES) >= 150, len(CASES)
    assert len({c.id for c in CASES}) == len(CASES), "case ids must be unique"


@pytest.mark.parametrize("case", [c for c in CASES if not c.sub], ids=lambda c: c.id)
def test_in_process(case: Case) -> None:
    ns = dict(_namespace())
    try:
        exec(case.code, ns)
    except Exception as e:  # noqa: BLE001 - the case says which exception it expects
        _check(case, e)
    else:
        _check(case, None)


@pytest.mark.parametrize("case", [c for c in CASES if c.sub], ids=lambda c: c.id)
def test_in_subprocess(case: Case) -> None:
    outcome, exc = _sub_outcomes()[case.id]
    _check_sub(case, exc, outcome)


def test_a_crash_in_a_batch_is_its_cases_and_the_rest_still_run() -> None:
    """The batch runner against cases that kill or exit their interpreter: each is reported
    as a crash of its own, and the cases after it run in a new interpreter."""
    cases = [C("batch-ok", "x = 1", None), C("batch-kill", "import os, signal; os.kill(os.getpid(), signal.SIGKILL)", None),
             C("batch-raise", "raise ValueError('v')", "v"), C("batch-exit", "import os; os._exit(3)", None),
             C("batch-last", "y = 2", None)]
    out = run_batch(cases, prelude="")  # the runner alone: no dispbench to import
    assert out["batch-ok"] == ("ok", None) and out["batch-last"] == ("ok", None)
    assert out["batch-kill"][0] == "crash (signal 9)" and out["batch-exit"][0].startswith("crash (exit 3")
    assert out["batch-raise"][0] == "ValueError" and str(out["batch-raise"][1]) == "v"
    # A hang is its case's too (the batch's time limit), and the next case still runs.
    out = run_batch([C("batch-hang", "import time; time.sleep(60)", None),
                     C("batch-after", "z = 3", None)], timeout_per_case=1, prelude="")
    assert out["batch-hang"][0].startswith("hang") and out["batch-after"] == ("ok", None)


def _table(all_subprocess: bool, start: str | None = None) -> None:
    """Print one line per case: id, PASS/FAIL, what happened (the before/after table);
    ``start``: resume at that case id (after an interpreter crash)."""
    ids = [c.id for c in CASES]
    for case in CASES[ids.index(start) if start else 0:]:
        if case.sub or all_subprocess:
            outcome, exc = run_batch([case], timeout_per_case=15)[case.id]
            check = lambda c=case, e=exc, o=outcome: _check_sub(c, e, o)  # noqa: E731
        else:
            ns = dict(_namespace())
            try:
                exec(case.code, ns)
                outcome, exc = "ok", None
            except Exception as e:  # noqa: BLE001
                outcome, exc = type(e).__name__, e
            check = lambda c=case, e=exc: _check(c, e)  # noqa: E731
        try:
            check()
            verdict = "PASS"
        except (AssertionError, pytest.fail.Exception):
            verdict = "FAIL"
        msg = " ".join(str(exc).split())[:110] if exc is not None else ""
        print(f"{case.id}\t{verdict}\t{outcome}\t{msg}", flush=True)


if __name__ == "__main__":
    _table("--all-subprocess" in sys.argv,
           sys.argv[sys.argv.index("--start") + 1] if "--start" in sys.argv else None)
