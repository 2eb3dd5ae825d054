"""User meshes: any file trimesh reads (OBJ, PLY, STL, glTF/GLB, OFF, ...) or a
``trimesh.Trimesh``, turned into a ``Scene``.

The mesh is welded by position (a file splits vertices at uv seams and hard edges; the
displaced surface needs one vertex per position, or it would crack there). The uv, when
present, is kept per face corner (F, 3, 2), so a seam stays a seam in the texture while the
positions are shared (``Scene``'s uv seam rule keeps the micro-surface closed). Vertex normals
are the file's when trimesh loaded them (averaged over the copies of a welded vertex), else
area-weighted (the sum of the adjacent faces' cross products, as for the built-in scenes). A
closed mesh wound inwards is turned outwards.

``Scene.from_trimesh`` builds the scene from ``trimesh_arrays``; this module imports neither
``scene.py`` nor the ``scenes`` package, so that there is no import loop between them.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from .camera import Camera
from .framing import light_above, numeric_reference, vertex_normals
from .images import file_sha256, is_image_path
from .validation import check_int_array, check_points

# A user mesh is seen from this direction, y up, as most mesh files are modelled.
MESH_VIEW_DIR = (0.35, -0.45, -1.0)
MESH_UP = (0.0, 1.0, 0.0)

# Positions closer than this fraction of the bounding-box diagonal are welded into one vertex.
WELD_REL = 1e-9


def read_trimesh(path: str | os.PathLike[str]) -> trimesh.Trimesh:
    """The triangle mesh in ``path`` (all of a multi-mesh file's geometry, concatenated), or a
    ValueError naming the file."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"path: mesh file {str(p)!r} cannot be read (no such file)")
    try:
        # Not force="mesh": that path drops the normals a single-mesh file carries.
        mesh = trimesh.load(p, process=False)
        if isinstance(mesh, trimesh.Scene):  # glTF and other multi-geometry files
            mesh = mesh.to_mesh()
    except Exception as e:  # trimesh raises many types for malformed files
        raise ValueError(f"path: mesh file {str(p)!r} cannot be read "
                         f"({type(e).__name__}: {e})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"path: mesh file {str(p)!r} holds no triangles")
    return mesh


def _file_normals(mesh: trimesh.Trimesh) -> np.ndarray | None:
    # trimesh keeps normals it loaded in its cache (its own exporters test the same key).
    n = mesh._cache.cache.get("vertex_normals")  # noqa: SLF001
    if n is None or np.shape(n) != mesh.vertices.shape:
        return None
    return np.asarray(n, np.float64)


def _corner_uv(mesh: trimesh.Trimesh) -> np.ndarray | None:
    uv = getattr(mesh.visual, "uv", None)
    if uv is None or len(uv) != len(mesh.vertices):
        return None
    return np.ascontiguousarray(np.asarray(uv, np.float64)[mesh.faces])


def weld(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Vertices (V,3) and faces (F,3) welded by position, per-vertex normals (V,3) and the uv
    per face corner (F,3,2) or None. Faces that become degenerate are dropped."""
    v = np.asarray(mesh.vertices, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    uv = _corner_uv(mesh)
    file_n = _file_normals(mesh)
    scale = float(np.linalg.norm(np.ptp(v, axis=0))) or 1.0
    keys = np.round((v - v.min(axis=0)) / (WELD_REL * scale)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    vw, fw = v[first], inverse[f]
    keep = (fw[:, 0] != fw[:, 1]) & (fw[:, 1] != fw[:, 2]) & (fw[:, 0] != fw[:, 2])
    fw = fw[keep]
    if uv is not None:
        uv = uv[keep]
    used = np.zeros(len(vw), bool)
    used[fw.ravel()] = True
    remap = np.cumsum(used) - 1
    vw, fw = vw[used], remap[fw]
    if file_n is not None:
        acc = np.zeros((len(first), 3))
        np.add.at(acc, inverse, file_n)
        nrm = acc[used]
        ln = np.linalg.norm(nrm, axis=1, keepdims=True)
        nrm = nrm / np.where(ln > 0, ln, 1.0) if np.all(ln > 0) else None
    else:
        nrm = None
    fw = np.ascontiguousarray(fw, np.int32)
    vw = np.ascontiguousarray(vw)
    if nrm is None:
        nrm = vertex_normals(vw, fw)
    return vw, fw, np.ascontiguousarray(nrm), uv


def trimesh_arrays(mesh: trimesh.Trimesh, uv: Any = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None,
                              trimesh.Trimesh]:
    """The arrays of a ``Scene`` made from ``mesh``: vertices and faces welded by position
    (a closed mesh wound inwards turned outwards), per-vertex normals from the mesh or
    area-weighted, the uv per face corner (from ``uv``, per vertex of ``mesh`` or per corner,
    or the mesh's own) or None, and the welded mesh as a Trimesh (for ``default_meta``).
    Refuses, naming the field, a mesh without faces and non-finite or oversized vertices."""
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"mesh: expected a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0:
        raise ValueError("mesh: has no faces (an empty Trimesh)")
    # Before welding, which rounds positions to a grid: NaN or 1e200 would make its keys
    # garbage and every face degenerate ("no faces"), hiding the real cause.
    check_points("mesh.vertices", np.asarray(mesh.vertices))
    check_int_array("mesh.faces", np.asarray(mesh.faces), 0, len(mesh.vertices) - 1,
                    "vertex index", (None, 3))
    if uv is not None:
        u = np.asarray(uv, np.float64)
        if u.ndim == 2 and u.shape == (len(mesh.vertices), 2):
            u = u[np.asarray(mesh.faces)]
        if u.shape != (len(mesh.faces), 3, 2):
            raise ValueError(f"uv: expected ({len(mesh.vertices)}, 2) per vertex or "
                             f"({len(mesh.faces)}, 3, 2) per face corner, got {u.shape}")
        mesh = mesh.copy()
        mesh.visual = trimesh.visual.TextureVisuals(uv=np.zeros((len(mesh.vertices), 2)))
    v, f, n, corner_uv = weld(mesh)
    if len(f) == 0:
        raise ValueError("mesh: every face is degenerate (zero length edges after welding "
                         f"positions closer than {WELD_REL:g} of the mesh's size)")
    if uv is not None:
        corner_uv = u if len(f) == len(mesh.faces) else None
        if corner_uv is None:
            raise ValueError("uv: the mesh has degenerate faces that welding drops; "
                             "give uv after cleaning the mesh")
    closed_mesh = trimesh.Trimesh(v, f, process=False)
    closed = bool(closed_mesh.is_watertight)
    if closed and closed_mesh.volume < 0:  # wound inwards: turn it outwards
        f = np.ascontiguousarray(f[:, ::-1])
        computed = vertex_normals(v, f)
        if np.einsum("ij,ij->", n, computed) < 0:  # the file's normals followed the winding
            n = -n
        closed_mesh = trimesh.Trimesh(v, f, process=False)
        if corner_uv is not None:
            corner_uv = np.ascontiguousarray(corner_uv[:, ::-1])
    return v, f, n, corner_uv, closed_mesh


def default_meta(sc: Any, mesh: trimesh.Trimesh) -> dict[str, Any]:
    """Camera, light, reference and, for a closed mesh, ``closed`` and an ``inside_point``
    of the Scene ``sc`` made from ``mesh``. The camera looks along ``MESH_VIEW_DIR`` (mostly
    -z), y up, as most mesh files are modelled, and is framed so that a bounding sphere of
    the displaced shell (centred on the bounding box) fits a square image's view."""
    reach = float(max(np.abs(sc.h_lo).max(), np.abs(sc.h_hi).max())
                  * np.linalg.norm(sc.normals, axis=1).max())
    v = sc.vertices
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    radius = float(np.linalg.norm(v - centre, axis=1).max()) + reach
    meta: dict[str, Any] = {
        "closed": bool(mesh.is_watertight),
        "camera": Camera.fit_sphere(centre, radius or 1.0, MESH_VIEW_DIR, up=MESH_UP).as_dict(),
        "light": light_above(sc.vertices, (1.5, 3.0, 2.0)),
        "reference": numeric_reference("a user mesh has no closed form"),
    }
    if meta["closed"]:
        p = inside_point(mesh)
        if p is not None:
            meta["inside_point"] = p
    return meta


def inside_point(mesh: trimesh.Trimesh, candidates: int = 64) -> list[float] | None:
    """A point well inside a closed mesh (the deepest of the box centre, the centroid and
    points pushed inwards from face centres), or None when none is inside."""
    scale = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    faces = np.linspace(0, len(mesh.faces) - 1, min(candidates, len(mesh.faces))).astype(int)
    c, fn = mesh.triangles_center[faces], mesh.face_normals[faces]
    pts = [mesh.bounds.mean(axis=0)[None], mesh.centroid[None]]
    pts += [c - d * scale * fn for d in (0.003, 0.01, 0.03, 0.1)]
    P = np.concatenate(pts)
    inside = mesh.contains(P)
    if not inside.any():
        return None
    P = P[inside]
    depth = np.array([np.linalg.norm(mesh.vertices - q, axis=1).min() for q in P])
    return P[int(np.argmax(depth))].tolist()


def file_fingerprints(params: Mapping[str, Any]) -> dict[str, Any]:
    """``params`` with every mesh ``path`` and texture ``image`` file replaced by its name and
    content hash, recursively: a scene cache key that changes when the file is edited."""

    def walk(key: str | None, v: Any) -> Any:
        if isinstance(v, Mapping):
            return {k: walk(k, x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [walk(None, x) for x in v]
        if key in ("path", "image") and is_image_path(v) and Path(v).is_file():
            return {"file": Path(v).name, "sha256": file_sha256(v)}
        return v

    return walk(None, dict(params))
