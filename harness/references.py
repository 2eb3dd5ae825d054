"""Ray sets and reference answers, cached beside the scene.

Every method in a sweep sees the same rays, so rays are generated once per (scene, ray set)
and stored together with the reference first hits in
``<cache>/references/<scene.key>/<rayset id>__<reference id>.npz``.

The reference (documented choice):

- **analytic** when the scene declares one: ``scene.meta["reference"] = {"type": "sphere",
  "center": c, "radius": r}`` gives the exact first ray/sphere intersection with t in
  [t_min, t_max] and the outward unit normal (p - c) / r. This is the limit surface, so the
  level-N error it shows is the discretisation error and falls as N grows.
- otherwise **numeric**: ``direct`` at ``factor`` (4) x the largest N swept on that scene in
  the suite, capped at ``cap`` (1024); per-face sweeps use ``factor`` x each face's level,
  capped at ``cap_per_face``. ``direct`` holds no micro-geometry, so the reference never runs
  out of memory, whatever N; its cost is time only (about O(N) cells per ray). It is the
  level-N_ref micro-surface, which converges to the limit surface as N_ref grows.

Derived ray sets (``shadow``, ``ao``) start from the *reference* primary hits, so they do not
depend on the method under test.

Every file carries a SHA-256 digest of its arrays (``datasets/scenes/cache.py``), checked on
load: a truncated, empty, corrupt or edited file is reported with a warning and regenerated,
never trusted. A derived set also records the digest of the primary file it was made from, so
a regenerated primary set regenerates its shadow and ao sets.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..datasets import Rays, Scene
from ..datasets.raysets import RAYSETS, RaySet
from ..datasets.scenes.cache import digest_arrays, read_verified
from ..methods.level import PER_FACE, resolve_level
from .results import save_npz_atomic
from .suite import DERIVED, Named, canonical


@dataclass
class Reference:
    """A ray set and its reference first hits (t +inf on a miss; prim -1 when unknown)."""

    rays: Rays
    t: np.ndarray
    prim: np.ndarray
    bary: np.ndarray
    normal: np.ndarray
    description: str
    path: Path
    digest: str = ""   # of the file's arrays
    source: str = ""   # a derived set: the digest of the primary file it was made from

    @property
    def hit(self) -> np.ndarray:
        """Rays the reference hits."""
        return np.isfinite(self.t)


def ray_generator(name: str) -> RaySet:
    """The ray set ``name`` from ``dispbench.datasets.raysets.RAYSETS``."""
    if name not in RAYSETS:
        raise ValueError(f"unknown ray set {name!r}; known: {', '.join(sorted(RAYSETS))}")
    return RAYSETS[name]


def call_generator(rs: RaySet, scene: Scene, params: dict[str, Any],
                   points: np.ndarray | None = None,
                   normals: np.ndarray | None = None) -> Rays:
    """Make the rays of ``rs`` for ``scene`` with the suite's ``params``; derived sets
    (shadow, ao) start from the given primary hit points and normals."""
    kwargs = {k: v for k, v in params.items() if k != "primary"}
    try:
        if rs.needs_hits:
            if points is None or normals is None:
                raise ValueError("needs primary hit points and normals")
            return rs.make(scene, points, normals, **kwargs)
        return rs.make(scene, **kwargs)
    except TypeError as e:
        raise ValueError(f"ray set {rs.make.__name__}: parameters {sorted(kwargs)}: {e}") from None


def rayset_id(rs: Named) -> str:
    """File-name-safe id of a ray set with its parameters."""
    return f"{rs.name}-{hashlib.sha1(rs.json().encode()).hexdigest()[:10]}"


def analytic_spec(scene: Scene) -> dict[str, Any] | None:
    """The scene's analytic reference, if it declares a supported one."""
    ref = scene.meta.get("reference")
    if isinstance(ref, dict) and ref.get("type") == "sphere":
        return ref
    return None


def reference_id(scene: Scene, ref_cfg: dict[str, Any]) -> tuple[str, str]:
    """(file-name id, human description) of the reference used for ``scene``."""
    a = analytic_spec(scene)
    if a is not None:
        return "sphere", f"analytic sphere r={a['radius']:g}"
    cfg = {k: ref_cfg[k] for k in ("method", "N", "factor", "cap", "cap_per_face")
           if k in ref_cfg}
    h = hashlib.sha1(canonical(cfg).encode()).hexdigest()[:8]
    if cfg.get("N") == PER_FACE:
        desc = (f"{cfg['method']} N=per-face x{cfg.get('factor', 4)} "
                f"(cap {cfg.get('cap_per_face', 4 * 3162)})")
    else:
        desc = f"{cfg['method']} N={cfg['N']}"
    return f"{cfg['method']}-{h}", desc


def sphere_hits(rays: Rays, center: Any, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact first ray/sphere hit in [t_min, t_max]: t (+inf on a miss) and outward normals."""
    c = np.asarray(center, np.float64)
    o, d = rays.origins, rays.directions
    oc = o - c
    a = np.einsum("ij,ij->i", d, d)
    b = np.einsum("ij,ij->i", d, oc)
    cc = np.einsum("ij,ij->i", oc, oc) - radius * radius
    disc = b * b - a * cc
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    # Numerically stable roots: q = -(b + sign(b) sqrt(disc)); t = q / a and cc / q.
    q = -(b + np.copysign(sq, b))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = q / a
        r2 = np.where(q != 0, cc / q, r1)
    t_near, t_far = np.minimum(r1, r2), np.maximum(r1, r2)
    lo, hi = rays.t_min, rays.t_max
    t = np.full(len(rays), np.inf)
    near_in = ok & (t_near >= lo) & (t_near <= hi)
    far_in = ok & ~near_in & (t_far >= lo) & (t_far <= hi)
    t[near_in] = t_near[near_in]
    t[far_in] = t_far[far_in]
    n = np.zeros((len(rays), 3))
    hit = np.isfinite(t)
    n[hit] = (o[hit] + t[hit, None] * d[hit] - c) / radius
    n[hit] /= np.linalg.norm(n[hit], axis=1, keepdims=True)
    return t, n


def reference_levels(scene: Scene, ref_cfg: dict[str, Any]) -> int | np.ndarray:
    """The detail level of the numeric reference on ``scene``."""
    if ref_cfg["N"] == PER_FACE:
        base = resolve_level(PER_FACE, scene, "reference: N").astype(np.int64)
        cap = int(ref_cfg.get("cap_per_face", 4 * 3162))
        return np.minimum(cap, int(ref_cfg.get("factor", 4)) * base).astype(np.int32)
    return int(ref_cfg["N"])


def reference_path(cache: Path, scene: Scene, rayset: Named, ref_cfg: dict[str, Any]) -> Path:
    """Where the ray set and its reference are cached."""
    rid, _ = reference_id(scene, ref_cfg)
    return Path(cache) / "references" / scene.key / f"{rayset_id(rayset)}__{rid}.npz"


def load(path: Path) -> Reference:
    """Read a cached ray set and reference after checking its digest; ValueError naming the
    file when it is unreadable, truncated or modified."""
    z = read_verified(Path(path))
    try:
        info = json.loads(str(z["info"]))
        rays = Rays(z["origins"], z["directions"], z["t_min"], z["t_max"], info["rayset"])
        return Reference(rays, z["t"], z["prim"], z["bary"], z["normal"],
                         info["description"], Path(path), str(z["digest_of"]),
                         str(info.get("source_digest", "")))
    except (KeyError, ValueError, TypeError) as e:
        raise ValueError(f"{path}: not a valid reference file ({e})") from None


def ensure(scene: Scene, rayset: Named, ref_cfg: dict[str, Any], cache: Path,
           threads: int = 0) -> Reference:
    """The cached ray set and reference, computing and caching them when missing, unreadable,
    modified, or (derived sets) made from another primary file."""
    path = reference_path(cache, scene, rayset, ref_cfg)
    fn = ray_generator(rayset.name)
    base = None
    if rayset.name in DERIVED:
        prim_params = rayset.params.get("primary", {})
        base = ensure(scene, Named("primary", dict(prim_params)), ref_cfg, cache, threads)
    if path.exists():
        try:
            ref = load(path)
        except ValueError as e:
            warnings.warn(f"reference cache: {e}; regenerating it", RuntimeWarning, stacklevel=2)
        else:
            if base is None or ref.source == base.digest:
                return ref
            warnings.warn(f"reference cache: {path} was made from another primary ray set; "
                          "regenerating it", RuntimeWarning, stacklevel=2)
    if base is not None:
        hit = base.hit
        points = base.rays.origins[hit] + base.t[hit, None] * base.rays.directions[hit]
        rays = call_generator(fn, scene, rayset.params, points, base.normal[hit])
    else:
        rays = call_generator(fn, scene, rayset.params)
    _, desc = reference_id(scene, ref_cfg)
    n = len(rays)
    a = analytic_spec(scene)
    if a is not None:
        t, normal = sphere_hits(rays, a.get("center", (0.0, 0.0, 0.0)), float(a["radius"]))
        prim = np.full(n, -1, np.int32)
        bary = np.zeros((n, 2))
    else:
        from ..methods import create

        m = create(ref_cfg["method"], N=reference_levels(scene, ref_cfg), threads=threads)
        m.prepare(scene)
        h = m.trace(rays)
        t, prim, bary, normal = h.t, h.prim, h.bary, h.normal
    info = {"rayset": rayset.name, "rayset_params": rayset.params, "description": desc,
            "scene": scene.name, "scene_key": scene.key,
            "source_digest": base.digest if base is not None else ""}
    arrays: dict[str, Any] = dict(
        origins=rays.origins, directions=rays.directions, t_min=rays.t_min, t_max=rays.t_max,
        t=t, prim=prim, bary=bary, normal=normal, info=np.asarray(canonical(info)))
    # digest_of: the digest of the other arrays, stored beside the verified "digest" so
    # that a derived set can name the exact primary file it was made from.
    arrays["digest_of"] = np.asarray(digest_arrays(arrays))
    arrays["digest"] = np.asarray(digest_arrays(arrays))
    save_npz_atomic(path, **arrays)
    return load(path)
