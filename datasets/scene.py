"""The Scene: a base triangle mesh with vertex normals, a displacement spec and its bounds."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import _displacement
from .displacement import Program, compile_spec, link_mesh, node_paths, spec_json
from .validation import check_finite, check_shape

# Level of the barycentric grid on which a user's h_range is checked against the heights.
_H_RANGE_CHECK_LEVEL = 8
# Shell padding relative to the scene's size: keeps a constant displacement's shell thick.
_REL_PAD = 1e-7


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
        ``(lo, hi)`` scalars or per-face arrays bounding the displacement. When omitted,
        conservative per-face bounds are computed by the C++ evaluators.
    uv
        Optional texture coordinates: (V,2) per vertex, or (F,3,2) per face corner (face-varying,
        as OBJ and glTF carry them). Across a uv seam, grid points on an edge take the uv of the
        edge's lowest-index face and base vertices that of the vertex's lowest-index face, so the
        micro-surface stays closed (``grid.hpp``).
    name, meta
        A name that encodes the scene's parameters, and free metadata (camera, light, ...).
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
    ) -> None:
        v = check_finite("vertices", check_shape("vertices", vertices, (None, 3)))
        n = check_finite("normals", check_shape("normals", normals, (None, 3)))
        f = _check_faces(faces, len(v))
        if len(n) != len(v):
            raise ValueError(f"normals: expected {len(v)} rows (one per vertex), got {len(n)}")
        uv_arr = None
        if uv is not None:
            uv_arr = _check_uv(uv, len(v), len(f))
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

        lo, hi = (self._given_bounds(h_range) if h_range is not None else self._computed_bounds())
        pad = _REL_PAD * self.size + 1e-6 * (hi - lo)
        self.h_lo: np.ndarray = lo - pad
        self.h_hi: np.ndarray = hi + pad
        for a in (self.vertices, self.faces, self.normals, self.h_lo, self.h_hi):
            a.flags.writeable = False
        self.key: str = self._key(h_range is not None)

    @classmethod
    def from_trimesh(cls, mesh: Any, displacement: Mapping[str, Any] | None = None,
                     uv: Any = None, name: str | None = None) -> Scene:
        """A scene from a ``trimesh.Trimesh``: welded by position, normals from the mesh or
        area-weighted, uv (per vertex or (F,3,2) per corner) from ``uv`` or the mesh's own
        (``dispbench.datasets.mesh_io``)."""
        from .mesh_io import scene_from_trimesh

        return scene_from_trimesh(mesh, displacement=displacement, uv=uv, name=name)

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
    def core_arrays(self) -> dict[str, np.ndarray]:
        """The mesh and program arrays as the C++ bindings take them."""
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
        return _displacement.eval_heights(
            **self.core_arrays(),
            face_ids=np.ascontiguousarray(face_ids, np.int32),
            bary=np.ascontiguousarray(bary, np.float64),
        )

    # -- bounds -------------------------------------------------------------------------
    def _computed_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = _displacement.face_bounds(**self.core_arrays(), threads=0)
        return np.asarray(lo), np.asarray(hi)

    def _given_bounds(self, h_range: tuple[Any, Any]) -> tuple[np.ndarray, np.ndarray]:
        if not isinstance(h_range, (tuple, list)) or len(h_range) != 2:
            raise ValueError(f"h_range: must be a pair (lo, hi), got {h_range!r}")
        F = self.num_faces
        lo = np.broadcast_to(np.asarray(h_range[0], np.float64), (F,)).copy()
        hi = np.broadcast_to(np.asarray(h_range[1], np.float64), (F,)).copy()
        check_finite("h_range", np.stack([lo, hi], axis=1))
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            raise ValueError(f"h_range: lo > hi at face {bad[0]} ({lo[bad[0]]} > {hi[bad[0]]})")
        # The heights themselves must lie inside the given range.
        bary = grid_barycentrics(_H_RANGE_CHECK_LEVEL)
        fid = np.repeat(np.arange(F, dtype=np.int32), len(bary))
        h = self.heights(fid, np.tile(bary, (F, 1))).reshape(F, len(bary))
        tol = 1e-9 * max(1.0, float(np.abs(h).max()))
        out = (h < lo[:, None] - tol) | (h > hi[:, None] + tol)
        if out.any():
            fi, si = np.argwhere(out)[0]
            raise ValueError(
                f"displacement outside h_range at face {fi}: h = {h[fi, si]:.6g} at barycentrics "
                f"{np.round(bary[si], 4).tolist()} is not in [{lo[fi]:.6g}, {hi[fi]:.6g}]"
            )
        return lo, hi

    def _key(self, user_range: bool) -> str:
        h = hashlib.sha256()
        for a in (self.vertices, self.faces, self.normals):
            h.update(np.ascontiguousarray(a).tobytes())
        if self.uv is not None:
            h.update(self.uv.tobytes())
        h.update(spec_json(self.displacement).encode())
        if user_range:
            h.update(self.h_lo.tobytes() + self.h_hi.tobytes())
        return h.hexdigest()[:16]

    def __repr__(self) -> str:
        return (
            f"Scene({self.name!r}, faces={self.num_faces}, vertices={len(self.vertices)}, "
            f"displacement={self.displacement['type']!r}, key={self.key})"
        )


def grid_barycentrics(N: int) -> np.ndarray:
    """All level-N grid barycentrics (i, j, k) / N, i + j + k = N, as an (M,3) array."""
    ij = [(i, j) for i in range(N + 1) for j in range(N + 1 - i)]
    g = np.array([(i, j, N - i - j) for i, j in ij], np.float64)
    return g / N


def _check_uv(uv: Any, num_vertices: int, num_faces: int) -> np.ndarray:
    a = np.asarray(uv)
    if a.ndim == 3:
        return check_finite("uv", check_shape("uv", a, (num_faces, 3, 2)))
    return check_finite("uv", check_shape("uv", a, (num_vertices, 2)))


def _check_faces(faces: Any, num_vertices: int) -> np.ndarray:
    a = np.asarray(faces)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"faces: expected shape (F, 3), got {a.shape}")
    if len(a) == 0:
        raise ValueError("faces: the mesh has no faces")
    if not np.issubdtype(a.dtype, np.integer):
        if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)):
            raise ValueError("faces: must hold integer vertex indices")
    bad = np.flatnonzero((a < 0).any(axis=1) | (a >= num_vertices).any(axis=1))
    if bad.size:
        raise ValueError(
            f"faces: face {bad[0]} = {a[bad[0]].tolist()} has an index out of range "
            f"[0, {num_vertices})"
        )
    return np.ascontiguousarray(a, np.int32)


def _check_orientation(v: np.ndarray, f: np.ndarray, n: np.ndarray) -> None:
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    fn = np.cross(p1 - p0, p2 - p0)
    area2 = np.linalg.norm(fn, axis=1)
    scale = np.linalg.norm(v.max(axis=0) - v.min(axis=0)) or 1.0
    bad = np.flatnonzero(area2 <= 1e-14 * scale * scale)
    if bad.size:
        raise ValueError(f"faces: face {bad[0]} is degenerate (zero area)")
    for c in range(3):
        d = np.einsum("ij,ij->i", n[f[:, c]], fn)
        bad = np.flatnonzero(d <= 0)
        if bad.size:
            raise ValueError(
                f"normals: the normal of vertex {f[bad[0], c]} points against face {bad[0]} "
                "(n . face normal <= 0); fix the winding or the normals"
            )
