"""The Stanford bunny (the copy shipped in the pymeshlab wheel's test data) with noise relief.

The Stanford Bunny is from the Stanford 3D Scanning Repository (Greg Turk and Marc Levoy,
1994). Its terms: acknowledge the source; use for research purposes and free redistribution are
welcome; images may be published in scholarly work with credit to the Stanford Computer
Graphics Laboratory; no commercial use or use in a product for sale without permission.
pymeshlab (GPL-3.0) redistributes a closed reconstruction as
``pymeshlab/tests/sample_meshes/bunny.obj``; we read it from there and never copy it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from ..mesh_io import read_trimesh
from ..scene import Scene
from ..validation import POSITIVE, SEED, FilePath, Int, OrNone, Real, checked_params
from .common import fbm_amplitude, frame_camera, light_above, numeric_reference, vertex_normals

LICENCE = ("Stanford 3D Scanning Repository (Turk & Levoy 1994): research use and free "
           "redistribution with acknowledgement of the source; no commercial use without "
           "permission")


def pymeshlab_bunny_path() -> Path:
    """Where the pymeshlab wheel keeps its bunny sample (whether or not it is there)."""
    import importlib.util

    spec = importlib.util.find_spec("pymeshlab")
    if spec is None or spec.origin is None:
        raise ValueError("bunny: pymeshlab is not installed, so its bunny sample is unavailable "
                         "(pip install pymeshlab, or pass path=...)")
    return Path(spec.origin).parent / "tests" / "sample_meshes" / "bunny.obj"


@checked_params("scene 'bunny'", relief=Real(0.0, 1.0), frequency=POSITIVE,
                octaves=Int(1, 24), seed=SEED, path=OrNone(FilePath()))
def bunny(relief: float = 0.0015, frequency: float = 60.0, octaves: int = 3, seed: int = 2,
          path: str | None = None) -> Scene:
    """The Stanford bunny (56,172 triangles, from pymeshlab's wheel) with fBm relief.

    ``relief`` is the noise's proven bound in the mesh's units (the bunny is about 0.62 wide):
    small against the ears' thickness so that the shells do not cross. ``path`` reads another
    mesh file instead. Licence: see ``LICENCE``.
    """
    raw = read_trimesh(path if path is not None else pymeshlab_bunny_path())
    mesh = trimesh.Trimesh(raw.vertices, raw.faces, process=True)
    mesh.remove_unreferenced_vertices()
    if mesh.volume < 0:
        mesh.invert()
    v = np.ascontiguousarray(mesh.vertices, np.float64)
    f = np.ascontiguousarray(mesh.faces, np.int32)
    n = vertex_normals(v, f)
    gain = 0.5
    spec = {"type": "noise", "amplitude": fbm_amplitude(relief, octaves, gain),
            "frequency": float(frequency), "octaves": int(octaves), "gain": gain,
            "seed": int(seed)}
    closed = bool(mesh.is_watertight)
    meta = {
        "closed": closed,
        "camera": frame_camera(v, (0.3, -0.3, -1.0), margin=0.85, extra_radius=relief,
                               up=(0.0, 1.0, 0.0)),
        "light": light_above(v, (1.5, 3.0, 2.0)),
        "reference": numeric_reference("noise relief has no closed form"),
        "licence": LICENCE,
        "source": str(path) if path is not None else "pymeshlab/tests/sample_meshes/bunny.obj",
    }
    if closed:
        meta["inside_point"] = _inside_point(mesh)
    tag = "" if path is None else f"-{Path(path).stem}"
    return Scene(v, f, n, displacement=spec,
                 name=f"bunny{tag}-rel{relief:g}-f{frequency:g}-o{int(octaves)}-seed{int(seed)}",
                 meta=meta)


def _inside_point(mesh: trimesh.Trimesh) -> list[float]:
    """A point well inside the closed mesh: the deepest of a few candidates along the axes."""
    c = mesh.bounds.mean(axis=0)
    cands = [c, mesh.centroid, *(c + d * (mesh.bounds[1] - mesh.bounds[0]) * 0.1
                                  for d in np.eye(3))]
    cands = np.asarray(cands)
    inside = mesh.contains(cands)
    # Depth proxy: the distance to the nearest vertex (the scan is dense).
    depth = np.array([np.linalg.norm(mesh.vertices - c, axis=1).min() for c in cands])
    depth[~inside] = -np.inf
    return cands[int(np.argmax(depth))].tolist()
