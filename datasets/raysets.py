"""Seeded ray sets for any scene: primary, shadow, ao, bounce, random, grazing and inside.

``shadow``, ``ao`` and ``bounce`` start from hit points, so they take points and normals (for
example from a method's primary ``Hits``) rather than the scene alone. Every set is
deterministic in its seed. ``RAYSETS`` lists them with one line each (``dispbench list``).

Every set takes ``order`` (the order its rays are traced in, which a geometry cache feels):
``"given"`` (the generator's order), ``"tiles"`` (8x8 pixel tiles, tiles in scanline order,
pixels in scanline order inside a tile; camera-based sets only) or ``"shuffled"`` (a
permutation seeded by ``order_seed``). A hit-based set keeps the order of the points it is
given, so tile-ordered shadow, ao or bounce rays come from tile-ordered primary rays.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .camera import Camera
from .rays import Rays
from .scene import Scene
from .secondary import offset_extent, spawn
from .validation import (
    MAX_COORD,
    SEED,
    Choice,
    Int,
    OrNone,
    Point,
    Real,
    check_finite,
    check_params,
    check_shape,
    checked_params,
)

ORDERS = ("given", "tiles", "shuffled")
TILE = 8  # pixels on a side of a tile of the "tiles" order
# Most rays one set may hold: 64 bytes of arrays per ray, so 3.2 GB here (a typo such as
# count=1e10 is refused instead of exhausting memory).
MAX_RAYS = 50_000_000
MAX_IMAGE_SIDE = 16384  # primary rays: largest width or height
MAX_PER_POINT = 1024    # ao: most rays per hit point
_ORDER = {"order": Choice(ORDERS), "order_seed": SEED}
_OFFSET = OrNone(Real(0.0, 1.0, hi_open=True, why="a fraction of the scene size"))
_COUNT = Int(1, MAX_RAYS)


def tile_order(width: int, height: int, tile: int = TILE) -> np.ndarray:
    """Indices of a row-major width x height image visited tile by tile: tiles of
    ``tile`` x ``tile`` pixels in scanline order of tiles, scanline order inside each tile
    (edge tiles are clipped)."""
    y, x = np.divmod(np.arange(width * height), width)
    tiles_x = -(-width // tile)
    key = ((y // tile) * tiles_x + x // tile) * (tile * tile) + (y % tile) * tile + x % tile
    return np.argsort(key, kind="stable")


def reorder(rays: Rays, order: str = "given", order_seed: int = 0,
            pixels: tuple[int, int] | None = None) -> Rays:
    """``rays`` in the named order (see the module docstring); ``pixels`` = (width, height)
    for camera-based sets, whose rays are row-major pixels."""
    if order == "given":
        return rays
    if order == "shuffled":
        if isinstance(order_seed, bool) or not isinstance(order_seed, (int, np.integer)):
            raise ValueError(f"order_seed: must be an integer, got {order_seed!r}")
        return rays.subset(np.random.default_rng(int(order_seed)).permutation(len(rays)))
    if order == "tiles":
        if pixels is None:
            raise ValueError(f"order: 'tiles' needs a camera-based ray set (pixels); "
                             f"{rays.name!r} has no pixels (use 'given' or 'shuffled')")
        return rays.subset(tile_order(*pixels))
    raise ValueError(f"order: unknown {order!r}; known: {', '.join(ORDERS)}")


@checked_params("ray set 'primary'", width=Int(1, MAX_IMAGE_SIDE),
                height=Int(1, MAX_IMAGE_SIDE), **_ORDER)
def primary(scene: Scene, width: int = 640, height: int = 480, order: str = "given",
            order_seed: int = 0) -> Rays:
    """One ray per pixel centre from the scene's camera (``meta["camera"]``), row-major
    unless ``order`` says otherwise."""
    if "camera" not in scene.meta:
        raise ValueError(f"scene {scene.name!r}: meta has no 'camera' for primary rays")
    if width * height > MAX_RAYS:
        raise ValueError(f"ray set 'primary': width x height = {width}x{height} is more "
                         f"than {MAX_RAYS:,} rays")
    rays = Camera(**scene.meta["camera"]).rays(int(width), int(height), name="primary")
    return reorder(rays, order, order_seed, (int(width), int(height)))


# Secondary-ray origins follow the one rule of ``secondary.py`` (offset along the geometric
# normal to the side the ray leaves by, t_min = 0). ``offset`` overrides its distance with a
# fraction of the scene size: a benchmark that starts every method's rays from one reference
# surface needs more than the distance between that surface and the coarser level-N surfaces
# it scores (the suites set it).
DEFAULT_OFFSET = None


def _offset(scene: Scene, offset: float | None) -> float | None:
    if offset is None:
        return None
    if not (isinstance(offset, (int, float)) and 0 <= offset < 1):
        raise ValueError(f"offset: must be a number in [0, 1) (a fraction of the scene size), "
                         f"got {offset!r}")
    return float(offset) * scene.size


def _points(points: Any, normals: Any) -> tuple[np.ndarray, np.ndarray]:
    p = check_finite("points", check_shape("points", points, (None, 3)))
    n = check_finite("normals", check_shape("normals", normals, (len(p), 3)))
    ln = np.linalg.norm(n, axis=1)
    bad = np.flatnonzero(ln == 0)
    if bad.size:
        raise ValueError(f"normals: row {bad[0]} is zero (a miss?); pass hit points only")
    return p, n / ln[:, None]


@checked_params("ray set 'shadow'", light=OrNone(Point()), offset=_OFFSET, **_ORDER)
def shadow(scene: Scene, points: Any, normals: Any, light: Any = None,
           offset: float | None = DEFAULT_OFFSET, order: str = "given",
           order_seed: int = 0) -> Rays:
    """From each hit point (offset by the secondary-ray rule, ``secondary.py``) toward the
    light (``meta["light"]`` unless given), unit directions, t_max just short of the light."""
    p, n = _points(points, normals)
    if light is None:
        if "light" not in scene.meta:
            raise ValueError(f"ray set 'shadow': scene {scene.name!r} has no meta['light'] "
                             "(pass light=[x, y, z])")
        light = Point()("light", scene.meta["light"])
    L = np.asarray(light, np.float64)
    o, t0 = spawn(p, n, L - p, offset_extent(scene), _offset(scene, offset))
    d = L - o
    dist = np.linalg.norm(d, axis=1)
    return reorder(Rays.make(o, d / dist[:, None], t0, dist * (1 - 1e-9), name="shadow"),
                   order, order_seed)


def _frame(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents completing each unit normal to an orthonormal frame."""
    a = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t = np.cross(n, a)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return t, np.cross(n, t)


def _cosine_dirs(rng: np.random.Generator, n: np.ndarray) -> np.ndarray:
    """Cosine-weighted unit directions about each unit normal."""
    u1, u2 = rng.random(len(n)), rng.random(len(n))
    r, phi = np.sqrt(u1), 2 * np.pi * u2
    t, b = _frame(n)
    d = (r * np.cos(phi))[:, None] * t + (r * np.sin(phi))[:, None] * b \
        + np.sqrt(np.maximum(0.0, 1 - u1))[:, None] * n
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@checked_params("ray set 'ao'", per_point=Int(1, MAX_PER_POINT),
                max_distance=Real(0.0, MAX_COORD), seed=SEED, offset=_OFFSET, **_ORDER)
def ao(scene: Scene, points: Any, normals: Any, per_point: int = 1, max_distance: float = 0.0,
       seed: int = 0, offset: float | None = DEFAULT_OFFSET, order: str = "given",
       order_seed: int = 0) -> Rays:
    """Cosine-weighted hemisphere rays about each hit normal (``per_point`` each, grouped by
    point), t_max = ``max_distance`` (0: a tenth of the scene size)."""
    p, n = _points(points, normals)
    rng = np.random.default_rng(seed)
    p, n = np.repeat(p, per_point, axis=0), np.repeat(n, per_point, axis=0)
    d = _cosine_dirs(rng, n)
    far = max_distance if max_distance > 0 else 0.1 * scene.size
    o, t0 = spawn(p, n, d, offset_extent(scene), _offset(scene, offset))
    return reorder(Rays.make(o, d, t0, far, name="ao"), order, order_seed)


@checked_params("ray set 'bounce'", seed=SEED, offset=_OFFSET, **_ORDER)
def bounce(scene: Scene, points: Any, normals: Any, seed: int = 0,
           offset: float | None = DEFAULT_OFFSET, order: str = "given",
           order_seed: int = 0) -> Rays:
    """The second bounce of a path tracer: from each hit point, offset by the secondary-ray
    rule (``secondary.py``), one cosine-weighted direction about the normal, unbounded t
    (the normals are used as given, so the hemisphere is the side they point to)."""
    p, n = _points(points, normals)
    d = _cosine_dirs(np.random.default_rng(seed), n)
    o, t0 = spawn(p, n, d, offset_extent(scene), _offset(scene, offset))
    return reorder(Rays.make(o, d, t0, name="bounce"), order, order_seed)


def bounding_sphere(scene: Scene) -> tuple[np.ndarray, float]:
    """Centre and radius of a sphere holding the whole displaced shell."""
    v = scene.vertices
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    ln = np.linalg.norm(scene.normals, axis=1)
    hmax = max(np.abs(scene.h_lo).max(), np.abs(scene.h_hi).max())
    return centre, float(np.linalg.norm(v - centre, axis=1).max() + hmax * ln.max())


def _sphere_dirs(rng: np.random.Generator, n: int) -> np.ndarray:
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@checked_params("ray set 'random'", count=_COUNT, seed=SEED, **_ORDER)
def random(scene: Scene, count: int = 100_000, seed: int = 0, order: str = "given",
           order_seed: int = 0) -> Rays:
    """Incoherent rays: chords between two uniform points of the bounding sphere (1.01 x)."""
    rng = np.random.default_rng(seed)
    c, R = bounding_sphere(scene)
    R *= 1.01
    a, b = c + R * _sphere_dirs(rng, count), c + R * _sphere_dirs(rng, count)
    same = np.linalg.norm(b - a, axis=1) < 1e-9 * R
    b[same] = 2 * c - a[same]  # a zero-length chord: take the antipode
    d = b - a
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return reorder(Rays.make(a, d, name="random"), order, order_seed)


@checked_params("ray set 'grazing'", count=_COUNT,
                max_angle_deg=Real(0.0, 90.0, why="degrees below the tangent plane"), seed=SEED,
                **_ORDER)
def grazing(scene: Scene, count: int = 100_000, max_angle_deg: float = 5.0,
            seed: int = 0, order: str = "given", order_seed: int = 0) -> Rays:
    """Rays nearly tangent to the displaced surface: each aims at a random point of the limit
    surface (uniform face, uniform barycentrics) along a tangent direction tilted into the surface
    by at most ``max_angle_deg``, starting a tenth of the scene size before it."""
    rng = np.random.default_rng(seed)
    F = scene.num_faces
    fid = rng.integers(0, F, count).astype(np.int32)
    b = rng.dirichlet([1.0, 1.0, 1.0], size=count)
    tri = scene.faces[fid]
    P = np.einsum("ij,ijk->ik", b, scene.vertices[tri])
    n = np.einsum("ij,ijk->ik", b, scene.normals[tri])
    S = P + scene.heights(fid, b)[:, None] * n
    nu = n / np.linalg.norm(n, axis=1, keepdims=True)
    t, bt = _frame(nu)
    phi = 2 * np.pi * rng.random(count)
    tang = np.cos(phi)[:, None] * t + np.sin(phi)[:, None] * bt
    elev = np.radians(max_angle_deg) * rng.random(count)
    d = np.cos(elev)[:, None] * tang - np.sin(elev)[:, None] * nu
    back = 0.1 * scene.size
    return reorder(Rays.make(S - back * d, d, name="grazing"), order, order_seed)


@checked_params("ray set 'inside'", count=_COUNT, seed=SEED, **_ORDER)
def inside(scene: Scene, count: int = 100_000, seed: int = 0, order: str = "given",
           order_seed: int = 0) -> Rays:
    """Uniform directions from the scene's ``meta["inside_point"]`` (closed scenes only)."""
    if not scene.meta.get("closed") or "inside_point" not in scene.meta:
        raise ValueError(f"scene {scene.name!r}: inside rays need a closed scene with "
                         "meta['inside_point']")
    rng = np.random.default_rng(seed)
    o = np.broadcast_to(np.asarray(scene.meta["inside_point"], np.float64), (count, 3))
    return reorder(Rays.make(o, _sphere_dirs(rng, count), name="inside"), order, order_seed)


@dataclass(frozen=True)
class RaySet:
    """A ray-set generator and what it needs."""

    make: Callable[..., Rays]
    description: str
    needs_hits: bool = False   # takes (scene, points, normals, ...)
    closed_only: bool = False


RAYSETS: dict[str, RaySet] = {
    "primary": RaySet(primary, "one ray per pixel from the scene camera (640x480 by default)"),
    "shadow": RaySet(shadow, "from primary hit points toward the scene light", needs_hits=True),
    "ao": RaySet(ao, "cosine-weighted hemisphere rays from primary hit points", needs_hits=True),
    "bounce": RaySet(bounce, "second path-tracing bounce: cosine-weighted, unbounded, from "
                     "primary hit points", needs_hits=True),
    "random": RaySet(random, "incoherent chords of the scene's bounding sphere"),
    "grazing": RaySet(grazing, "nearly tangent to the surface (within 5 deg), aimed at it"),
    "inside": RaySet(inside, "uniform directions from the inside point (closed scenes)",
                     closed_only=True),
}


def make_rays(name: str, scene: Scene, **params: Any) -> Rays:
    """The named ray set for ``scene`` (hit-based sets need ``points=`` and ``normals=``)."""
    if name not in RAYSETS:
        raise ValueError(f"unknown ray set {name!r}; known: {', '.join(RAYSETS)}")
    return RAYSETS[name].make(scene, **params)


def check_rayset_params(name: str, params: Any, where: str | None = None) -> dict[str, Any]:
    """Check a ray set's parameters without a scene (a suite's ``rays`` tables, when the
    suite is read): unknown names list the known ones, bad values name the parameter. A
    hit-based set's ``primary`` table is checked as the primary set's parameters."""
    if name not in RAYSETS:
        raise ValueError(f"unknown ray set {name!r}; known: {', '.join(RAYSETS)}")
    rs = RAYSETS[name]
    w = where or f"ray set {name!r}"
    skip = ("primary",) if rs.needs_hits else ()
    out = check_params(w, rs.make, params, skip=skip)
    if "primary" in out:
        out["primary"] = check_rayset_params("primary", out["primary"], f"{w}: primary")
    return out
