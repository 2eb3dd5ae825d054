"""The Scene: a base triangle mesh with vertex normals, a displacement spec and its bounds."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import _displacement
from .displacement import Program, compile_spec, link_mesh, node_paths, spec_json
from .validation import (
    MAX_COORD,
    as_real_array,
    check_finite,
    check_int_array,
    check_magnitude,
    check_points,
    check_shape,
    first_bad,
)

# Shell padding relative to the scene's size: keeps a constant displacement's shell thick.
_REL_PAD = 1e-7
# Accepted vertex-normal lengths. Normals are not renormalised (h is measured along them), but
# a length far from 1 makes shells absurdly thick or thin against the scene (normals x 1e20:
# a 1e13-thick shell from a 1e-7 pad) and overflows the kernels' products (x 1e200).
NORMAL_LENGTH_RANGE = (1e-6, 1e6)
# Thickest shell accepted, relative to the mesh's size (see Scene._check_shell).
MAX_REL_SHELL = 1e6
# A face is degenerate when twice its area is at most this fraction of its longest edge
# squared (a scale-free shape test: its smallest height under 1e-14 of its longest edge).
DEGENERATE_REL_AREA = 1e-14
# Smallest mesh extent (bounding-box diagonal) accepted: the bottom of the documented range
# of coordinates (1e-100 to MAX_COORD), over which every tracer is tested
# (tests/test_scale_range.py).
MIN_SIZE = 1e-100
# A user's h_range is checked against the heights at the vertices and the level-K grid points
# of every face (K = 32, lowered on large meshes to about 10^6 heights in all).
H_RANGE_SAMPLE_LEVEL = 32
H_RANGE_MAX_SAMPLES = 1_000_000


class Scene:
    """A displaced base mesh, the input every method prepares.

    Parameters
    ----------
    vertices, faces, normals
        (V,3) positions, (F,3) vertex indices wound so that each face's geometric normal
        agrees with its vertex normals, and (V,3) vertex normals (not renormalised here).
    displacement
        A spec dict such as ``{"type": "sphere", "radius": 1.0}``
        (see ``dispbench.datasets.displacement.SPEC_TYPES``).
    h_range
        ``(lo, hi)`` scalars or per-face arrays bounding the displacement. Conservative
        per-face bounds are always computed by the C++ evaluators (an enclosure, usually a
        little wider than the true range). A given range is refused only where it is shown
        wrong (a height sampled at the vertices, the level-32 grid points or the centroid of
        a face lies outside it); otherwise the scene is traced with the union of it and the
        computed bounds, so the shells are never narrower than what is proven and a wider
        range widens them.
    uv
        Optional texture coordinates: (V,2) per vertex, or (F,3,2) per face corner (face-varying,
        as OBJ and glTF carry them). Across a uv seam, grid points on an edge take the uv of the
        edge's lowest-index face and base vertices that of the vertex's lowest-index face, so the
        micro-surface stays closed (``grid.hpp``).
    name, meta
        A name that encodes the scene's parameters, and free metadata (camera, light, ...).
    bounds_from
        A scene over the same base mesh (vertices, faces, normals, uv; ValueError otherwise)
        whose computed per-face bounds are reused on the faces this displacement cannot have
        changed (``Scene.changed_faces``' rule, from the programs): bitwise the bounds computed
        afresh, at the cost of the changed faces only. ``Scene.edited`` passes it.
    """

    def __init__(
        self,
        vertices: Any,
        faces: Any,
        normals: Any,
        displacement: Mapping[str, Any] | None = None,
        h_range: tuple[Any, Any] | None = None,
        uv: Any = None,
        name: str = "custom",
        meta: Mapping[str, Any] | None = None,
        *,
        bounds_from: Scene | None = None,
    ) -> None:
        v = check_points("vertices", vertices)
        n = check_finite("normals", check_shape("normals", normals, (None, 3)))
        f = _check_faces(faces, len(v))
        if len(n) != len(v):
            raise ValueError(f"normals: expected {len(v)} rows (one per vertex), got {len(n)}")
        _check_normal_lengths(n)
        uv_arr = None
        if uv is not None:
            uv_arr = _check_uv(uv, len(v), len(f))
        if not isinstance(name, str):
            raise ValueError(f"name: must be a string, got {name!r}")
        if meta is not None and not isinstance(meta, Mapping):
            raise ValueError(f"meta: must be a dict, got {type(meta).__name__}")
        _check_orientation(v, f, n)

        self.vertices: np.ndarray = v
        self.faces: np.ndarray = f
        self.normals: np.ndarray = n
        self.uv: np.ndarray | None = uv_arr
        program = compile_spec(displacement or {"type": "constant", "value": 0.0})
        textures = [path for t, path in node_paths(program) if t == "texture"]
        if textures and uv_arr is None:
            raise ValueError(
                f"uv: {textures[0]} is a texture, which needs uv, but the scene has "
                "none (pass uv=(V, 2) or (F, 3, 2))"
            )
        self.program: Program = link_mesh(program, v, f, n)
        self.displacement: dict[str, Any] = self.program.spec
        self.name = name
        self.meta: dict[str, Any] = dict(meta or {})
        # The C++ copy of the arrays, made once: the evaluators read it for the bounds below,
        # and every tracer built on this scene reads it (bounds added once they are known).
        self._core = _displacement.SceneData(**self.core_arrays())

        lo, hi = self._computed_bounds(bounds_from)
        self._computed = (lo.copy(), hi.copy())
        if h_range is not None:
            lo, hi = self._given_bounds(h_range, lo, hi)
        pad = _REL_PAD * self.size + 1e-6 * (hi - lo)
        self.h_lo: np.ndarray = lo - pad
        self.h_hi: np.ndarray = hi + pad
        self._check_shell()
        self._core.set_bounds(self.h_lo, self.h_hi)
        for a in (self.vertices, self.faces, self.normals, self.h_lo, self.h_hi):
            a.flags.writeable = False
        self._base_hash = self._hash(h_range is not None)
        self._key_cache: tuple[str, str] | None = None

    @classmethod
    def from_trimesh(cls, mesh: Any, displacement: Mapping[str, Any] | None = None,
                     uv: Any = None, name: str | None = None,
                     meta: Mapping[str, Any] | None = None) -> Scene:
        """A scene from a ``trimesh.Trimesh``: welded by position, normals from the mesh or
        area-weighted, uv (per vertex or (F,3,2) per corner) from ``uv`` or the mesh's own
        (``dispbench.datasets.mesh_io``); without ``meta``, a camera framing the mesh, a light
        and, for a closed mesh, an inside point."""
        from .mesh_io import default_meta, trimesh_arrays

        if name is not None and not isinstance(name, str):
            raise ValueError(f"name: must be a string, got {name!r}")
        v, f, n, corner_uv, welded = trimesh_arrays(mesh, uv)
        sc = cls(v, f, n, displacement=displacement, uv=corner_uv, name=name or "mesh",
                 meta=meta)
        if not meta:
            sc.meta.update(default_meta(sc, welded))
        return sc

    # -- sizes ---------------------------------------------------------------------------
    @property
    def num_faces(self) -> int:
        """Number of base triangles."""
        return int(len(self.faces))

    @property
    def size(self) -> float:
        """Diagonal of the base mesh's bounding box: the unit of relative errors."""
        ext = self.vertices.max(axis=0) - self.vertices.min(axis=0)
        return float(np.linalg.norm(ext)) or 1.0

    def memory_bytes(self) -> int:
        """Bytes of the base mesh arrays (vertices, normals, faces, uv, bounds)."""
        arrs = [self.vertices, self.normals, self.faces, self.h_lo, self.h_hi]
        if self.uv is not None:
            arrs.append(self.uv)
        return int(sum(a.nbytes for a in arrs))

    # -- arrays for the C++ core -----------------------------------------------------------
    @property
    def core(self) -> Any:
        """The scene as one C++ ``SceneData`` (``dispbench.datasets._displacement``): mesh, uv,
        bounds and displacement program, copied once when the scene is made and shared by
        every tracer built on it (each holds a reference, not a copy)."""
        return self._core

    def core_arrays(self) -> dict[str, np.ndarray]:
        """The mesh and program arrays that ``SceneData`` is built from (without bounds)."""
        return {
            "vertices": self.vertices,
            "normals": self.normals,
            "faces": self.faces,
            "uv": self.corner_uv() if self.uv is not None else np.zeros((0, 2)),
            **self.program.arrays(),
        }

    def corner_uv(self) -> np.ndarray:
        """The uv per face corner, (F,3,2) (per-vertex uv gathered through the faces)."""
        if self.uv is None:
            raise ValueError(f"uv: scene {self.name!r} has none")
        if self.uv.ndim == 3:
            return self.uv
        return np.ascontiguousarray(self.uv[self.faces])

    def heights(self, face_ids: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Displacement h of the continuous surface at (face, barycentrics (a, b, c))."""
        fid = check_int_array("face_ids", face_ids, 0, self.num_faces - 1, "face id", (None,))
        b = check_finite("bary", check_shape("bary", bary, (len(fid), 3)))
        return _displacement.eval_heights(self._core, face_ids=fid, bary=b)

    # -- bounds -------------------------------------------------------------------------
    def _computed_bounds(self, bounds_from: Scene | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
        """The evaluators' conservative per-face bounds, refused when not finite (a spec whose
        values overflow double, e.g. a constant 1e308 scaled by 10, or noise gain 1e300); with
        ``bounds_from``, computed on the faces whose program inputs changed only."""
        F = self.num_faces
        if bounds_from is None:
            lo, hi = _displacement.face_bounds(self._core, threads=0)
            lo, hi = np.asarray(lo), np.asarray(hi)
            todo = np.arange(F)
        else:
            from .edits import program_changed_faces

            if not isinstance(bounds_from, Scene):
                raise ValueError(f"bounds_from: must be a Scene, got "
                                 f"{type(bounds_from).__name__}")
            todo = program_changed_faces(bounds_from, self)
            lo, hi = (a.copy() for a in bounds_from._computed)
            if todo.size:
                sub_lo, sub_hi = _displacement.face_bounds_of(self._core, faces=todo, threads=0)
                lo[todo], hi[todo] = sub_lo, sub_hi
        f = first_bad(~np.isfinite(lo) | ~np.isfinite(hi) | (lo > hi))
        if f is not None:
            raise ValueError(
                f"displacement: the bound on face {f} is [{lo[f]:g}, {hi[f]:g}], not a finite "
                f"range: the spec's values overflow double ({spec_json(self.displacement)[:200]})"
            )
        # The bound covers the heights, but a NaN height has no bound: sample each face.
        bary = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1 / 3, 1 / 3, 1 / 3]], np.float64)
        n = len(todo)
        if n == 0:
            return lo, hi
        h = self.heights(np.repeat(todo.astype(np.int32), 4),
                         np.tile(bary, (n, 1))).reshape(n, 4)
        i = first_bad(~np.isfinite(h))
        if i is not None:
            f = int(todo[i])
            raise ValueError(f"displacement: the height on face {f} is not finite "
                             f"({h[i].tolist()} at its corners and centre)")
        return lo, hi

    def _given_bounds(self, h_range: tuple[Any, Any], clo: np.ndarray, chi: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """A user's (lo, hi), refused only where it is shown wrong: where a sampled height (at
        the vertices, the level-``H_RANGE_SAMPLE_LEVEL`` grid points and the centroid of each
        face, see ``_range_samples``) lies outside it. Accepted, it is traced as its union with the
        evaluators' conservative bound (clo, chi), so the shell is never narrower than what
        is proven: that bound is an enclosure, wider than the true range (for the sphere
        displacement on the icosahedron [-0.000536, 0.259651] against the true [0, 0.25841]),
        so a correct range need not contain it."""
        if not isinstance(h_range, (tuple, list)) or len(h_range) != 2:
            raise ValueError(f"h_range: must be a pair (lo, hi), got {h_range!r}")
        F = self.num_faces
        ends = []
        for name, x in (("h_range[0]", h_range[0]), ("h_range[1]", h_range[1])):
            a = as_real_array(name, x).astype(np.float64)
            if a.ndim > 1 or (a.ndim == 1 and a.shape != (F,)):
                raise ValueError(f"{name}: expected a scalar or shape ({F},) (one per face), "
                                 f"got {a.shape}")
            ends.append(check_finite(name, np.broadcast_to(a, (F,)).copy()))
        lo, hi = ends
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            raise ValueError(f"h_range: lo > hi at face {bad[0]} ({lo[bad[0]]} > {hi[bad[0]]})")
        bary, h = self._range_samples()
        # Heights are rounded as lengths of the scene: a vertex of a sphere's icosahedron
        # has h = +-1e-16, not 0, and a correct range [0, ...] must not be refused for it.
        tol = 1e-12 * (self.size + np.maximum(np.abs(lo), np.abs(hi)))
        out = (h < (lo - tol)[:, None]) | (h > (hi + tol)[:, None])
        fi = first_bad(out)
        if fi is not None:
            k = int(np.flatnonzero(out[fi])[0])
            raise ValueError(
                f"h_range: at face {fi}, [{lo[fi]:.6g}, {hi[fi]:.6g}] does not contain the "
                f"displacement's height {h[fi, k]:.6g} at barycentrics "
                f"{np.round(bary[k], 6).tolist()}; widen it, or omit h_range to use the "
                "computed bounds")
        return np.minimum(lo, clo), np.maximum(hi, chi)

    def _range_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """The barycentrics (P, 3) of the level-K grid points of a face (the vertices among
        them) and its centroid, and the heights (F, P) there; K = ``H_RANGE_SAMPLE_LEVEL``,
        or lower so that a large mesh takes about ``H_RANGE_MAX_SAMPLES`` heights in all."""
        F = self.num_faces
        K = H_RANGE_SAMPLE_LEVEL
        while K > 1 and F * (K + 1) * (K + 2) // 2 > H_RANGE_MAX_SAMPLES:
            K -= 1
        bary = np.vstack([grid_barycentrics(K), np.full((1, 3), 1 / 3)])  # and the centroid
        P = len(bary)
        h = self.heights(np.repeat(np.arange(F, dtype=np.int32), P), np.tile(bary, (F, 1)))
        return bary, h.reshape(F, P)

    def _check_shell(self) -> None:
        """Every shell corner p + h n must be a representable coordinate."""
        h = np.maximum(np.abs(self.h_lo), np.abs(self.h_hi))
        nlen = np.linalg.norm(self.normals, axis=1)[self.faces].max(axis=1)
        reach = np.abs(self.vertices).max(axis=1)[self.faces].max(axis=1) + h * nlen
        f = first_bad(~np.isfinite(reach) | (reach > MAX_COORD))
        if f is not None:
            raise ValueError(
                f"displacement: the shell of face {f} reaches {reach[f]:g} (bound "
                f"[{self.h_lo[f]:g}, {self.h_hi[f]:g}] along normals of length {nlen[f]:g}), "
                f"beyond {MAX_COORD:g}; rescale the displacement"
            )
        # A shell millions of times thicker than the mesh makes every method's work per ray
        # (cells walked, march samples) absurd without being wrong: refuse it.
        thick = (self.h_hi - self.h_lo) * nlen
        f = first_bad(thick > MAX_REL_SHELL * self.size)
        if f is not None:
            raise ValueError(
                f"displacement: the shell of face {f} is {thick[f]:g} thick, more than "
                f"{MAX_REL_SHELL:g} x the mesh's size ({self.size:g}); rescale the displacement"
            )

    @property
    def key(self) -> str:
        """Hash of everything that changes what is computed on this scene: the mesh, uv, the
        spec, a user's bounds and the meta (camera, eye height, image size, per-face levels,
        reference), which ray sets and references read. A property, so that meta set after
        construction (as the generators do) is covered."""
        mj = meta_json(self.meta)
        if self._key_cache is None or self._key_cache[0] != mj:
            h = self._base_hash.copy()
            h.update(b"meta" + mj.encode())
            self._key_cache = (mj, h.hexdigest()[:16])
        return self._key_cache[1]

    def _hash(self, user_range: bool) -> Any:
        h = hashlib.sha256()
        for a in (self.vertices, self.faces, self.normals):
            h.update(np.ascontiguousarray(a).tobytes())
        if self.uv is not None:
            h.update(b"uv" + self.uv.tobytes())
        h.update(spec_json(self.displacement).encode())
        if user_range:
            h.update(self.h_lo.tobytes() + self.h_hi.tobytes())
        return h

    # -- edits (datasets/edits.py) --------------------------------------------------------
    def faces_touched_by(self, uv_rect: Any) -> np.ndarray:
        """Faces whose heights may change when the texels of the scene's textures inside the
        image-space rectangle ``uv_rect = (u0, v0, u1, v1)`` are edited ([0, 1]^2 is the
        whole image, before the spec's ``scale``), from the faces' uv coverage: conservative
        (every face that reads one of those texels is named), sorted int32. The ``faces`` to
        pass to ``Method.update`` after such an edit."""
        from .edits import faces_touched_by

        return faces_touched_by(self, uv_rect)

    def edited(self, displacement: Mapping[str, Any], name: str | None = None) -> Scene:
        """This scene's base mesh, uv and meta with another displacement, its per-face bounds
        computed only on the faces the new displacement can change (``bounds_from``): what an
        editor calls after each edit, then ``Method.update(new, faces)``. Bitwise the scene
        ``Scene(...)`` would build (same bounds, same key)."""
        return Scene(self.vertices, self.faces, self.normals, displacement=displacement,
                     uv=self.uv, name=self.name if name is None else name, meta=self.meta,
                     bounds_from=self)

    def changed_faces(self, other: Scene) -> np.ndarray:
        """Faces whose heights or shell bounds may differ in ``other``, a scene over the same
        base mesh (ValueError otherwise): from the compiled programs, not from samples (none
        if equal, the faces reading changed texels, or all). Conservative, sorted int32."""
        from .edits import changed_faces

        return changed_faces(self, other)

    def __repr__(self) -> str:
        return (
            f"Scene({self.name!r}, faces={self.num_faces}, vertices={len(self.vertices)}, "
            f"displacement={self.displacement['type']!r}, key={self.key})"
        )


def meta_json(meta: Mapping[str, Any]) -> str:
    """Canonical JSON of a scene's meta (sorted keys; tuples as lists; arrays by dtype, shape
    and a content hash), identical before and after a cache round trip."""
    def enc(o: Any) -> Any:
        if isinstance(o, np.ndarray):
            a = np.ascontiguousarray(o)
            return {"__array__": str(a.dtype), "shape": list(a.shape),
                    "sha256": hashlib.sha256(a.tobytes()).hexdigest()}
        if isinstance(o, np.generic):
            return o.item()
        return repr(o)
    return json.dumps(dict(meta), sort_keys=True, separators=(",", ":"), default=enc)


def grid_barycentrics(N: int) -> np.ndarray:
    """All level-N grid barycentrics (i, j, k) / N, i + j + k = N, as an (M,3) array."""
    ij = [(i, j) for i in range(N + 1) for j in range(N + 1 - i)]
    g = np.array([(i, j, N - i - j) for i, j in ij], np.float64)
    return g / N


def _check_uv(uv: Any, num_vertices: int, num_faces: int) -> np.ndarray:
    a = as_real_array("uv", uv)
    if a.ndim == 3:
        return check_magnitude("uv", check_finite("uv", check_shape("uv", a, (num_faces, 3, 2))))
    return check_points("uv", a, num_vertices, 2)


def _check_faces(faces: Any, num_vertices: int) -> np.ndarray:
    a = as_real_array("faces", faces)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"faces: expected shape (F, 3), got {a.shape}")
    if len(a) == 0:
        raise ValueError("faces: the mesh has no faces")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a) & (a == np.round(a))):
        raise ValueError("faces: must hold integer vertex indices")
    bad = np.flatnonzero((a < 0).any(axis=1) | (a >= num_vertices).any(axis=1))
    if bad.size:
        raise ValueError(
            f"faces: face {bad[0]} = {a[bad[0]].tolist()} has an index out of range "
            f"[0, {num_vertices})"
        )
    return check_int_array("faces", a, 0, num_vertices - 1, "vertex index")


def _check_normal_lengths(n: np.ndarray) -> None:
    lo, hi = NORMAL_LENGTH_RANGE
    length = np.abs(n).max(axis=1)  # within a factor sqrt(3) of |n|, and never overflows
    row = first_bad((length < lo) | (length > hi))
    if row is not None:
        raise ValueError(
            f"normals[{row}] = {n[row].tolist()}: its length is outside [{lo:g}, {hi:g}]; "
            "normals are directions along which h is measured, so scale the displacement "
            "instead"
        )


def _unit_edges(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each face's edge vectors p1 - p0 and p2 - p0, scaled per face by the power of two that
    brings its largest edge component into [1, 2): exact, so the tests below decide on a
    face's shape alone, the same at every scale (at 1e-90 the plain cross product's squared
    norm underflowed to 0), and nothing overflows. A face with no extent gets zeros."""
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    e1, e2, e3 = p1 - p0, p2 - p0, p2 - p1
    big = np.maximum(np.abs(e1).max(axis=1), np.maximum(np.abs(e2).max(axis=1),
                                                       np.abs(e3).max(axis=1)))
    _, ex = np.frexp(np.where(big > 0, big, 1.0))
    return np.ldexp(e1, 1 - ex[:, None]), np.ldexp(e2, 1 - ex[:, None])


def _check_orientation(v: np.ndarray, f: np.ndarray, n: np.ndarray) -> None:
    ext = v.max(axis=0) - v.min(axis=0)
    top = float(ext.max())
    size = top * float(np.linalg.norm(ext / top)) if top > 0 else 0.0  # no underflow
    if size < MIN_SIZE:
        raise ValueError(f"vertices: the mesh's extent (bounding-box diagonal) is {size:g}, "
                         f"below the smallest supported {MIN_SIZE:g}; rescale the scene")
    e1, e2 = _unit_edges(v, f)
    fn = np.cross(e1, e2)
    area2 = np.linalg.norm(fn, axis=1)
    longest = np.maximum(np.einsum("ij,ij->i", e1, e1), np.einsum("ij,ij->i", e2, e2))
    longest = np.maximum(longest, np.einsum("ij,ij->i", e2 - e1, e2 - e1))
    # Twice the area against the longest edge squared: twice the sine of a sliver's angle.
    bad = np.flatnonzero(area2 <= DEGENERATE_REL_AREA * longest)
    if bad.size:
        raise ValueError(f"faces: face {bad[0]} is degenerate (zero area: twice its area is "
                         f"at most {DEGENERATE_REL_AREA:g} of its longest edge squared)")
    for c in range(3):
        d = np.einsum("ij,ij->i", n[f[:, c]], fn)
        bad = np.flatnonzero(d <= 0)
        if bad.size:
            raise ValueError(
                f"normals: the normal of vertex {f[bad[0], c]} points against face {bad[0]} "
                "(n . face normal <= 0); fix the winding or the normals"
            )
