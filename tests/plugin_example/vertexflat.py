"""``vertexflat``: the level-1 micro-surface (each base triangle with its three displaced
corners), traced with trimesh's Embree-backed ray intersector (``trimesh.ray.ray_pyembree``).

It is the worked example of a method module in docs/new-method.md: a class with ``name``, ``knob``,
``description`` and ``params``, validated parameters, ``prepare``, ``_trace`` and
``memory_bytes``; registered here through the ``dispbench.methods`` entry-point group.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
import trimesh
from trimesh.ray import ray_pyembree

from dispbench import BuildStats, Hits, Method, Rays, Scene


class VertexFlat(Method):
    """Flat triangles through the displaced base vertices (equals ``direct`` at N = 1)."""

    name: ClassVar[str] = "vertexflat"
    knob: ClassVar[str] = "N"
    description: ClassVar[str] = "example plug-in: level-1 micro-surface via trimesh + Embree"
    params: ClassVar[dict[str, str]] = {"N": "must be 1", "threads": "ignored (one Embree call)"}
    smoke_params: ClassVar[dict[str, Any]] = {"N": 1}         # the one level it accepts
    bad_params: ClassVar[tuple[dict[str, Any], ...]] = ({"N": 2},)

    def __init__(self, N: int = 1, threads: int = 0, **unknown: Any) -> None:
        super().__init__(threads=threads, **unknown)
        if N != 1:
            raise ValueError(f"vertexflat: N must be 1, got {N!r}")
        self.N = 1
        self._mesh: trimesh.Trimesh | None = None

    def prepare(self, scene: Scene) -> BuildStats:
        t0 = time.perf_counter()
        F = scene.faces
        # Displaced corners, per face, from the scene's own C++ evaluator.
        bary = np.tile(np.eye(3), (len(F), 1))
        h = scene.heights(np.repeat(np.arange(len(F)), 3), bary).reshape(-1, 3)
        S = scene.vertices[F] + h[..., None] * scene.normals[F]
        self._mesh = trimesh.Trimesh(S.reshape(-1, 3), np.arange(3 * len(F)).reshape(-1, 3),
                                     process=False)
        self._intersector = ray_pyembree.RayMeshIntersector(self._mesh)
        self.scene = scene
        return BuildStats(time.perf_counter() - t0, self.memory_bytes(), len(F))

    def _trace(self, rays: Rays) -> Hits:
        assert self._mesh is not None
        n = len(rays)
        t = np.full(n, np.inf)
        prim = np.full(n, -1, np.int32)
        idx_tri, idx_ray, loc = self._intersector.intersects_id(
            rays.origins, rays.directions, multiple_hits=True, return_locations=True)
        dlen2 = np.einsum("ij,ij->i", rays.directions, rays.directions)
        tt = np.einsum("ij,ij->i", loc - rays.origins[idx_ray], rays.directions[idx_ray])
        tt /= dlen2[idx_ray]
        ok = (tt >= rays.t_min[idx_ray]) & (tt <= rays.t_max[idx_ray])
        for r, f, tv in zip(idx_ray[ok], idx_tri[ok], tt[ok], strict=True):
            if tv < t[r]:
                t[r], prim[r] = tv, f
        hit = prim >= 0
        bary = np.zeros((n, 2))
        normal = np.zeros((n, 3))
        if hit.any():
            tri = self._mesh.triangles[prim[hit]]
            pts = rays.origins[hit] + t[hit, None] * rays.directions[hit]
            bc = trimesh.triangles.points_to_barycentric(tri, pts)
            bary[hit] = bc[:, 1:]
            normal[hit] = self._mesh.face_normals[prim[hit]]
        return Hits(t, prim, bary, normal)

    def memory_bytes(self) -> int:
        if self._mesh is None:
            return 0
        return int(self._mesh.vertices.nbytes + self._mesh.faces.nbytes)
