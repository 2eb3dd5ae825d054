"""A small seeded renderer that shades any method's hits.

Each sample pass traces jittered primary rays through the method (``Camera.rays``), then from
every hit one shadow ray towards the point light (``scene.meta["light"]`` unless given) and
``ao_rays`` cosine-weighted ambient-occlusion rays (``raysets.shadow`` and ``raysets.ao``, the
same generators the benchmarks use), all through the SAME method, so a picture shows exactly
the surface that method intersects. Secondary rays start on the hit point offset along the
(viewer-facing) normal by a distance relative to the scene's size. Everything random comes
from ``numpy.random.default_rng(seed)``, so an image is a pure function of its parameters and
is cached under ``.cache/renders/`` by them (and the scene's key).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ..datasets import Camera, Scene, make_scene, raysets
from ..datasets.atomic import write_bytes_atomic, write_npy_atomic, write_text_atomic
from ..methods import registry
from ..methods.level import NAMED, PER_FACE, SCREEN, check_level, resolve_level

# Bump when the shading changes, so that stale cached images are not reused.
RENDER_VERSION = 3
MODES = ("ao", "shade", "normals")
# Secondary-ray origin offset along the normal, relative to the scene's size. Large enough to
# clear the float error of a hit point, small against the finest micro-triangle we render.
_OFFSET_REL = 1e-6
# Ambient-occlusion rays see this far, relative to the scene's size.
_AO_REACH_REL = 0.3
_BACKGROUND = np.array([0.93, 0.94, 0.96])
_ALBEDO = np.array([0.80, 0.62, 0.45])   # clay, unless scene.meta["albedo"] says otherwise
_AMBIENT = 0.18
_DIFFUSE = 0.9


@dataclass
class RenderInfo:
    """What a render measured: the method's memory, build and trace seconds, rays traced."""

    key: str
    memory_bytes: int = 0
    micro_triangles: int = 0
    build_s: float = 0.0
    trace_s: float = 0.0
    rays_traced: int = 0
    seconds: float = 0.0
    cached: bool = False
    params: dict[str, Any] = field(default_factory=dict)


def default_cache_dir() -> Path:
    """``$DISPBENCH_CACHE/renders`` (default ``.cache/renders`` under the working directory)."""
    return Path(os.environ.get("DISPBENCH_CACHE", ".cache")) / "renders"


def render(scene: Scene | str, method_name: str, N: Any, *args: Any, **options: Any
           ) -> np.ndarray:
    """Render ``scene`` with method ``method_name`` at level ``N``: an (H, W, 3) float image.
    The further arguments are those of ``render_with_info`` (``out`` writes a PNG)."""
    return render_with_info(scene, method_name, N, *args, **options)[0]


def render_with_info(
    scene: Scene | str,
    method_name: str,
    N: Any,
    width: int = 320,
    height: int = 320,
    spp: int = 4,
    seed: int = 0,
    mode: str = "ao",
    *,
    ao_rays: int = 2,
    threads: int = 0,
    method_params: Mapping[str, Any] | None = None,
    cache: bool = True,
    cache_dir: str | Path | None = None,
    out: str | Path | None = None,
    progress: bool = True,
    camera: Camera | Mapping[str, Any] | None = None,
    light: Any = None,
) -> tuple[np.ndarray, RenderInfo]:
    """An (H, W, 3) float image of ``scene`` traced by ``method_name`` at level ``N``, and its
    ``RenderInfo``; the image and info are cached together.

    ``N`` is an integer, a per-face int array, or ``"adaptive"`` (the scene's
    ``meta["N_per_face"]``). ``mode`` is ``"ao"`` (direct light, shadows and ambient
    occlusion), ``"shade"`` (direct light and shadows) or ``"normals"``. ``camera`` (a Camera
    or its dict) and ``light`` (a point) replace the scene's own; ``out`` writes a PNG.
    """
    sc = make_scene(scene) if isinstance(scene, str) else scene
    cam_dict = _camera_dict(camera if camera is not None else sc.meta.get("camera"), sc)
    light_pt = None if light is None and "light" not in sc.meta else \
        _light(light if light is not None else sc.meta["light"])
    _check_args(sc, width, height, spp, seed, mode, ao_rays, light_pt)
    levels = _levels(sc, N)
    params = {
        "version": RENDER_VERSION, "scene": sc.name, "scene_key": sc.key,
        "method": method_name, "N": _level_tag(levels), "method_params": dict(method_params or {}),
        "width": int(width), "height": int(height), "spp": int(spp), "seed": int(seed),
        "mode": mode, "ao_rays": int(ao_rays) if mode == "ao" else 0,
        "camera": cam_dict, "light": light_pt,
        "albedo": sc.meta.get("albedo"),
    }
    key = hashlib.sha256(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:20]
    cdir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    img_path, info_path = cdir / f"{key}.npy", cdir / f"{key}.json"
    if cache and img_path.exists() and info_path.exists():
        img = np.load(img_path)
        info = RenderInfo(**{**json.loads(info_path.read_text()), "cached": True})
    else:
        t0 = time.perf_counter()
        method = _make_method(method_name, levels, threads, method_params)
        stats = method.prepare(sc)
        img, trace_s, n_rays = _render_passes(sc, method, Camera(**cam_dict), light_pt,
                                              int(width), int(height), int(spp), int(seed),
                                              mode, int(ao_rays), progress)
        info = RenderInfo(key, int(method.memory_bytes()), int(stats.micro_triangles),
                          float(stats.build_s), trace_s, n_rays, time.perf_counter() - t0,
                          False, params)
        if cache:  # atomic: a full disk leaves no half image for the next run to load
            write_npy_atomic(img_path, img)
            write_text_atomic(info_path, json.dumps({**info.__dict__, "cached": False},
                                                    default=str))
    if out is not None:
        save_png(img, out)
    return img, info


def save_png(img: np.ndarray, path: str | Path) -> Path:
    """Write an (H, W, 3) float image in [0, 1] as a PNG (matplotlib ``imsave``), atomically:
    a failed write leaves no file (or the old one)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(path)
    buf = io.BytesIO()
    plt.imsave(buf, np.clip(img, 0.0, 1.0), format=p.suffix.lstrip(".").lower() or "png")
    write_bytes_atomic(p, buf.getvalue())
    return p


# -- parameters ----------------------------------------------------------------------------
def _camera_dict(camera: Any, sc: Scene) -> dict[str, Any]:
    if camera is None:
        raise ValueError(f"render: scene {sc.name!r} has no meta['camera'] (pass camera=)")
    if isinstance(camera, Camera):
        return camera.as_dict()
    if not isinstance(camera, Mapping):
        raise ValueError(f"camera: expected a Camera or a dict of its fields, got {camera!r}")
    try:
        return Camera(**camera).as_dict()
    except TypeError as e:
        raise ValueError(f"camera: {e}") from None


def _light(light: Any) -> list[float]:
    a = np.asarray(light, np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"light: expected a finite point (x, y, z), got {light!r}")
    return a.tolist()


def _check_args(sc: Scene, width: int, height: int, spp: int, seed: int, mode: str,
                ao_rays: int, light: Any) -> None:
    for name, v in (("width", width), ("height", height), ("spp", spp)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"render: {name} must be an integer >= 1, got {v!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"render: seed must be an integer >= 0, got {seed!r}")
    if mode not in MODES:
        raise ValueError(f"render: mode must be one of {', '.join(MODES)}, got {mode!r}")
    if isinstance(ao_rays, bool) or not isinstance(ao_rays, (int, np.integer)) or ao_rays < 1:
        raise ValueError(f"render: ao_rays must be an integer >= 1, got {ao_rays!r}")
    if mode != "normals" and light is None:
        raise ValueError(f"render: scene {sc.name!r} has no meta['light'] (pass light=)")


def _levels(sc: Scene, N: Any) -> int | np.ndarray:
    """An integer level as given (the cache key names it), any other level resolved for
    ``sc`` (methods/level.py); ``"adaptive"`` is render's name for ``"per-face"``."""
    if isinstance(N, str) and N == "adaptive":
        N = PER_FACE
    if isinstance(N, str) and N not in NAMED:
        raise ValueError(f"render: N must be an integer, per-face levels, 'adaptive' or "
                         f"'{SCREEN}', got {N!r}")
    lv = check_level(N, sc.num_faces, "render: N")
    return lv if isinstance(lv, int) else resolve_level(lv, sc, "render: N")


def _level_tag(levels: int | np.ndarray) -> Any:
    if isinstance(levels, np.ndarray):
        digest = hashlib.sha256(np.ascontiguousarray(levels).tobytes()).hexdigest()[:12]
        return f"per-face:max{int(levels.max())}:{digest}"
    return levels


def _make_method(name: str, levels: int | np.ndarray, threads: int,
                 method_params: Mapping[str, Any] | None) -> Any:
    cls = registry.get(name) if name in registry.names() else None
    if cls is None:
        raise ValueError(f"render: unknown method {name!r}; known: {', '.join(registry.names())}")
    kw = dict(method_params or {})
    if "N" in cls.params:
        kw.setdefault("N", levels)
    elif cls.knob not in kw:
        raise ValueError(f"render: method {name!r} has no N; give its knob {cls.knob!r} in "
                         f"method_params (--param {cls.knob}=...)")
    return registry.create(name, threads=threads, **kw)


# -- the passes ----------------------------------------------------------------------------
def _render_passes(sc: Scene, method: Any, cam: Camera, light: Any, W: int, H: int, spp: int,
                   seed: int, mode: str, ao_rays: int,
                   progress: bool) -> tuple[np.ndarray, float, int]:
    rng = np.random.default_rng(seed)
    albedo = np.asarray(sc.meta.get("albedo", _ALBEDO), np.float64)
    acc = np.zeros((H * W, 3))
    trace_s, n_rays = 0.0, 0
    bar = tqdm(range(spp), desc=f"render {sc.name} {method.name}", unit="spp",
               disable=not progress, leave=False)
    for _ in bar:
        rays = cam.rays(W, H, name="render", jitter=rng.random((H * W, 2)))
        t0 = time.perf_counter()
        hits = method.trace(rays)
        trace_s += time.perf_counter() - t0
        n_rays += len(rays)
        color = np.tile(_BACKGROUND, (H * W, 1))
        hit = np.flatnonzero(hits.hit)
        if hit.size:
            d = rays.directions[hit]
            n = hits.normal[hit]
            n = n * np.where(np.einsum("ij,ij->i", n, d) > 0, -1.0, 1.0)[:, None]
            if mode == "normals":
                color[hit] = 0.5 * (n + 1.0)
            else:
                p = rays.origins[hit] + hits.t[hit, None] * d
                direct, s1, k1 = _direct_light(method, sc, light, p, n)
                ambient = np.full(hit.size, 1.0)
                if mode == "ao":
                    ambient, s2, k2 = _occlusion(method, sc, p, n, ao_rays, rng)
                    s1, k1 = s1 + s2, k1 + k2
                trace_s += s1
                n_rays += k1
                color[hit] = albedo * (_AMBIENT * ambient + _DIFFUSE * direct)[:, None]
        acc += color
    img = acc.reshape(H, W, 3) / spp
    # Display gamma (sRGB-like 2.2): the images are for looking at, not for measuring.
    return np.clip(img, 0.0, 1.0) ** (1 / 2.2), trace_s, n_rays


def _timed_hits(method: Any, rays: Any) -> tuple[np.ndarray, float]:
    t0 = time.perf_counter()
    blocked = method.trace(rays).hit
    return blocked, time.perf_counter() - t0


def _direct_light(method: Any, sc: Scene, light: Any, p: np.ndarray,
                  n: np.ndarray) -> tuple[np.ndarray, float, int]:
    L = np.asarray(light, np.float64)
    to_l = L - p
    cos = np.einsum("ij,ij->i", n, to_l) / np.linalg.norm(to_l, axis=1)
    lit = np.flatnonzero(cos > 0)
    out = np.zeros(len(p))
    if lit.size == 0:
        return out, 0.0, 0
    rays = raysets.shadow(sc, p[lit], n[lit], light=L, offset=_OFFSET_REL)
    blocked, dt = _timed_hits(method, rays)
    out[lit] = np.where(blocked, 0.0, cos[lit])
    return out, dt, int(lit.size)


def _occlusion(method: Any, sc: Scene, p: np.ndarray, n: np.ndarray, k: int,
               rng: np.random.Generator) -> tuple[np.ndarray, float, int]:
    rays = raysets.ao(sc, p, n, per_point=k, max_distance=_AO_REACH_REL * sc.size,
                      seed=int(rng.integers(2**63)), offset=_OFFSET_REL)
    blocked, dt = _timed_hits(method, rays)
    return 1.0 - blocked.reshape(len(p), k).mean(axis=1), dt, len(p) * k
