"""Which base faces a displacement edit can change: the texture rectangle a face's heights read,
and the faces whose heights differ between two scenes over the same base mesh.

Both answers are conservative (a face named may be unchanged; a face not named is unchanged,
bit for bit) and come from the compiled programs and the uv alone, never from sampling heights:
a sample can miss a change between its points, a program comparison cannot.

A texture node's heights at a point read the four texels around ``(su u W - 0.5, sv v H -
0.5)`` (``texture.hpp``); a face's points have uv inside the box of its corners' uv and, on its
edges and corners, of the uv its neighbours give the same points (``grid.hpp`` takes a seam
point's uv from the lowest-index face), so a face reads at most the texels of the box of every
corner uv at its three vertices, plus one texel.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .displacement import SPEC_TYPES, node_paths
from .validation import check_finite

if TYPE_CHECKING:
    from .scene import Scene

# Header length of a texture node's parameters: H, W, wrap, su, sv, amplitude, offset.
_TEX_HEADER = 7
# Slack, in texels, for the rounding of interpolated uv (texture.hpp uses 1e-9).
_SLACK = 1e-6


def face_uv_boxes(scene: Scene) -> np.ndarray:
    """(F, 4) uv boxes ``(u0, v0, u1, v1)`` holding every uv a face's grid points use: the box
    of all corner uv at its three vertices (its own corners, and the neighbours' across a seam)."""
    cuv = scene.corner_uv()  # (F, 3, 2)
    V = len(scene.vertices)
    vlo = np.full((V, 2), np.inf)
    vhi = np.full((V, 2), -np.inf)
    idx = scene.faces.ravel()
    flat = cuv.reshape(-1, 2)
    np.minimum.at(vlo, idx, flat)
    np.maximum.at(vhi, idx, flat)
    lo = vlo[scene.faces].min(axis=1)
    hi = vhi[scene.faces].max(axis=1)
    return np.concatenate([lo, hi], axis=1)


def _texture_nodes(scene: Scene) -> list[tuple[int, str, dict[str, float]]]:
    """(node, path, header) of every texture node of the scene's program."""
    prog = scene.program
    out = []
    for node, (kind, path) in enumerate(node_paths(prog)):
        if kind != "texture":
            continue
        q = prog.params[prog.param_off[node]:prog.param_off[node] + _TEX_HEADER]
        out.append((node, path, {"H": int(q[0]), "W": int(q[1]), "wrap": bool(q[2]),
                                 "su": float(q[3]), "sv": float(q[4])}))
    return out


def _axis_hits(lo: np.ndarray, hi: np.ndarray, n: int, wrap: bool, t0: int, t1: int
               ) -> np.ndarray:
    """Faces whose texel index range [lo, hi] (continuous coordinates, before the +1 texel of
    the bilinear footprint) meets the texel rows/cols t0..t1 of an axis of n texels."""
    a = np.floor(lo - _SLACK)
    b = np.floor(hi + _SLACK) + 1
    if not wrap:
        a = np.clip(a, 0, n - 1)
        b = np.clip(b, 0, n - 1)
        return (a <= t1) & (b >= t0)
    full = b - a + 1 >= n
    a0 = np.mod(a, n)
    b0 = b - (a - a0)  # same length, starting in [0, n)
    meets = ((a0 <= t1) & (b0 >= t0)) | ((a0 <= t1 + n) & (b0 >= t0 + n))
    return full | meets


def faces_reading_texels(scene: Scene, node: int, rows: tuple[int, int],
                         cols: tuple[int, int]) -> np.ndarray:
    """Sorted face ids whose heights may read texel rows ``rows[0]..rows[1]`` and columns
    ``cols[0]..cols[1]`` (inclusive) of the texture at program node ``node``."""
    tex = {n: h for n, _, h in _texture_nodes(scene)}
    if node not in tex:
        raise ValueError(f"node: program node {node} of scene {scene.name!r} is not a texture")
    h = tex[node]
    box = face_uv_boxes(scene)
    x0, x1 = h["su"] * box[:, 0] * h["W"] - 0.5, h["su"] * box[:, 2] * h["W"] - 0.5
    y0, y1 = h["sv"] * box[:, 1] * h["H"] - 0.5, h["sv"] * box[:, 3] * h["H"] - 0.5
    # A negative scale is refused by the spec (scale > 0), so x0 <= x1.
    hit = _axis_hits(x0, x1, h["W"], h["wrap"], cols[0], cols[1]) & \
        _axis_hits(y0, y1, h["H"], h["wrap"], rows[0], rows[1])
    return np.flatnonzero(hit).astype(np.int32)


def texel_rect(uv_rect: Any, H: int, W: int) -> tuple[tuple[int, int], tuple[int, int]] | None:
    """The texel rows and columns whose centres ``((c + 0.5) / W, (r + 0.5) / H)`` lie in the
    image-space rectangle ``(u0, v0, u1, v1)`` (None when there are none)."""
    r = check_finite("uv_rect", np.asarray(uv_rect, dtype=np.float64))
    if r.shape != (4,) or r[0] > r[2] or r[1] > r[3]:
        raise ValueError(f"uv_rect: must be (u0, v0, u1, v1) with u0 <= u1 and v0 <= v1, "
                         f"got {np.asarray(uv_rect).tolist()}")
    c0 = max(0, int(np.ceil(r[0] * W - 0.5)))
    c1 = min(W - 1, int(np.floor(r[2] * W - 0.5)))
    r0 = max(0, int(np.ceil(r[1] * H - 0.5)))
    r1 = min(H - 1, int(np.floor(r[3] * H - 0.5)))
    if c0 > c1 or r0 > r1:
        return None
    return (r0, r1), (c0, c1)


def faces_touched_by(scene: Scene, uv_rect: Any) -> np.ndarray:
    """Faces whose heights may change when the texels of every texture inside the image-space
    rectangle ``uv_rect = (u0, v0, u1, v1)`` change (image coordinates: [0, 1]^2 is the whole
    image, before the spec's ``scale``). Conservative; sorted int32."""
    nodes = _texture_nodes(scene)
    if not nodes:
        raise ValueError(f"uv_rect: scene {scene.name!r} has no texture displacement")
    out = np.zeros(0, np.int32)
    for node, _, h in nodes:
        rect = texel_rect(uv_rect, h["H"], h["W"])
        if rect is not None:
            out = np.union1d(out, faces_reading_texels(scene, node, *rect))
    return out.astype(np.int32)


def same_base_mesh(a: Scene, b: Scene) -> str | None:
    """Why ``b`` does not have ``a``'s base mesh (vertices, faces, normals, uv), or None."""
    for name in ("vertices", "faces", "normals"):
        x, y = getattr(a, name), getattr(b, name)
        if x.shape != y.shape or not np.array_equal(x, y):
            return f"its {name} differ from the prepared scene's"
    if (a.uv is None) != (b.uv is None) or (a.uv is not None and (
            a.uv.shape != b.uv.shape or not np.array_equal(a.uv, b.uv))):
        return "its uv differ from the prepared scene's"
    return None


def changed_faces(old: Scene, new: Scene) -> np.ndarray:
    """Faces whose heights or shell bounds may differ between ``old`` and ``new`` (same base
    mesh, else ValueError): none when the programs are equal, the faces reading the changed
    texels when only texels of textures of unchanged size differ, all faces otherwise (another
    amplitude, seed, frequency, type); and any face whose bounds differ. Conservative; sorted
    int32."""
    out = program_changed_faces(old, new)
    # The shells too (a user's h_range, or bounds computed otherwise).
    bounds = np.flatnonzero((old.h_lo != new.h_lo) | (old.h_hi != new.h_hi))
    return np.union1d(out, bounds).astype(np.int32)


def program_changed_faces(old: Scene, new: Scene) -> np.ndarray:
    """``changed_faces`` from the programs alone (no bounds read: ``new`` may not have them
    yet, as when Scene's constructor reuses ``old``'s bounds)."""
    why = same_base_mesh(old, new)
    if why is not None:
        raise ValueError(f"scene: an update needs the prepared scene's base mesh; {why}")
    F = old.num_faces
    everything = np.arange(F, dtype=np.int32)
    po, pn = old.program, new.program
    for k in ("kind", "param_off", "child_off", "child_count", "children"):
        if not np.array_equal(getattr(po, k), getattr(pn, k)):
            return everything
    if po.params.shape != pn.params.shape:
        return everything
    diff = np.flatnonzero(po.params != pn.params)
    out = np.zeros(0, np.int32)
    if diff.size:
        tex = {n: h for n, _, h in _texture_nodes(old)}
        node_of = np.searchsorted(po.param_off, diff, side="right") - 1
        for node in np.unique(node_of):
            at = diff[node_of == node] - po.param_off[node]
            h = tex.get(int(node))
            if h is None or at.min() < _TEX_HEADER or at.max() >= _TEX_HEADER + h["H"] * h["W"]:
                return everything  # a parameter other than texels (or a non-texture node)
            rows, cols = np.divmod(at - _TEX_HEADER, h["W"])
            out = np.union1d(out, faces_reading_texels(
                old, int(node), (int(rows.min()), int(rows.max())),
                (int(cols.min()), int(cols.max()))))
    return out.astype(np.int32)


def stale_face(old: Scene, new: Scene, faces: np.ndarray) -> int | None:
    """A face that may have changed from ``old`` to ``new`` but is not in ``faces``, or None."""
    missing = np.setdiff1d(changed_faces(old, new), faces)
    return int(missing[0]) if missing.size else None


def edit_texture(spec: dict[str, Any], uv_rect: Any, fn: Any) -> dict[str, Any]:
    """A copy of the displacement ``spec`` whose every texture image has the texels inside the
    image-space ``uv_rect`` replaced by ``fn(block)`` (the block of old texels, same shape)."""
    def walk(s: dict[str, Any]) -> dict[str, Any]:
        s = dict(s)
        st = SPEC_TYPES[s["type"]]
        if s["type"] == "texture":
            img = np.array(s["image"], dtype=np.float64)
            rect = texel_rect(uv_rect, *img.shape)
            if rect is not None:
                (r0, r1), (c0, c1) = rect
                img[r0:r1 + 1, c0:c1 + 1] = fn(img[r0:r1 + 1, c0:c1 + 1])
            s["image"] = img
        for key in st.children:
            s[key] = [walk(c) for c in s[key]] if st.list_children else walk(s[key])
        return s
    return walk(spec)
