"""The leak benchmark (``dispbench leaks``): rays from inside each closed scene must all hit.

For every closed scene (icosphere, icosphere-smooth, bumpy, pottery), level (N in 1, 4, 37,
100, 1000, and random per-face N) and method, it traces ``--rays`` (default 10^7) uniform
directions from the scene's ``meta["inside_point"]`` and counts the misses; the expected
figure is 0 everywhere. Not a test: at 10^7 rays per row it runs for hours on two cores.

Resumable: rays go in seeded chunks (chunk k of a row always holds the same rays) and each
row's running totals are written atomically to ``<results>/leaks/<row>.json`` after every
chunk, so a killed run loses at most one chunk and a rerun continues where it stopped. Each
row records the fingerprint of the code that traced it (``code_fingerprint``: the compiled
extensions and the Python sources of the data floor, of ``methods/*.py`` and of the row's
method); a row traced by other code is started again, never topped up, and a change to one
method retraces only that method's rows.
``<results>/leaks.md`` is rewritten from those files after every row. A configuration that
cannot be built (a method's memory guard) becomes a row saying so. The methods traced by
default are those declaring ``leak_benchmark`` (``Method``; harness/declared.py).
"""

from __future__ import annotations

import argparse
import functools
import gc
import hashlib
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ..datasets.atomic import write_text_atomic
from .cli_common import add_plugin_option, positive_int

SCENES = ("icosphere", "icosphere-smooth", "bumpy", "pottery")
LEVELS: tuple[int | str, ...] = (1, 4, 37, 100, 1000, "random")
CHUNK = 100_000
# Random per-face levels: uniform in [1, RANDOM_N_MAX], seeded by the scene name.
RANDOM_N_MAX = 64


FAMILIES = ("uniform", "vertices")
# The vertices family tessellates the scene (float32 points, int32 triangles): not above this.
VERTEX_FAMILY_MAX_TRIANGLES = 50_000_000


# Shared files of the methods package that decide no answer (code_fingerprint leaves them out).
NOT_ANSWERS = frozenset({"registry.py", "__init__.py"})


@functools.cache
def code_fingerprint(method: str, family: str = "uniform") -> str:
    """12 hex digits of sha256 over what decides one row's answers: the data floor (the
    datasets package: its Python and its compiled extension), the methods package's shared
    Python (``methods/*.py`` but the registry and the package's ``__init__``, which only map
    names to classes and decide no answer, so that adding a method retraces nothing) and the
    method's own folder (its Python and extension) and those of the classes it derives from
    (a method deriving from another's class runs that one's traversal), plus, for the
    vertices family, the compiled tessellator that makes its rays (``_tessellator``: only the
    extension, so that a change to that method's Python, which makes no ray, retraces only
    that method's rows). Git state is
    not enough: a wheel install has none, and a rebuild with other flags changes answers too.
    Per method, so a change to one method retraces only its rows."""
    import importlib
    import pkgutil
    import sys

    methods = importlib.import_module("..methods", __package__)
    datasets = importlib.import_module("..datasets", __package__)
    own = _method_folders(method)
    prefixes = [datasets.__name__ + "."] + [f"{methods.__name__}.{m}." for m in own]
    for pkg in [datasets] + [importlib.import_module(f"{methods.__name__}.{m}") for m in own]:
        for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if info.name.rsplit(".", 1)[-1].startswith("_") or info.ispkg:
                importlib.import_module(info.name)  # extensions and plug-in packages
    files: set[Path] = set()
    for name, mod in list(sys.modules.items()):
        f = getattr(mod, "__file__", None)
        if f and any(name.startswith(p) for p in prefixes):
            files.add(Path(f))
    files.update(p for d in datasets.__path__ for p in Path(d).rglob("*.py"))
    if family == "vertices":
        files.add(Path(_tessellator().__file__))
    for d in methods.__path__:
        files.update(p for p in Path(d).glob("*.py") if p.name not in NOT_ANSWERS)
        for m in own:
            files.update((Path(d) / m).rglob("*.py"))
    h = hashlib.sha256()
    for p in sorted(files, key=lambda p: p.name + str(p)):
        if "__pycache__" not in p.parts:
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:12]


def default_methods() -> list[str]:
    """The methods ``dispbench leaks`` traces without ``--method``: every registered method
    declaring ``leak_benchmark``."""
    from .declared import leak_methods

    return leak_methods()


def _tessellator() -> Any:
    """The extension whose ``tessellate`` makes the vertices family's rays: the welded
    level-N tessellation in float32, the points the pre-tessellated triangles share."""
    from ..methods.pretess import _pretess

    return _pretess


def _method_folders(method: str) -> list[str]:
    """The method folders (methods/<folder>/) holding the method's class and its bases."""
    import importlib

    methods = importlib.import_module("..methods", __package__)
    registry = importlib.import_module("..methods.registry", __package__)
    prefix = methods.__name__ + "."
    out: list[str] = []
    for cls in registry.get(method).__mro__:
        mod = cls.__module__
        if not mod.startswith(prefix):
            continue
        folder = mod[len(prefix):].split(".")[0]
        if folder not in out and any((Path(d) / folder).is_dir() for d in methods.__path__):
            out.append(folder)
    return out or [method]


def row_key(scene: str, level: int | str, method: str, family: str = "uniform") -> str:
    """File stem of one row."""
    suffix = "" if family == "uniform" else f"-{family}"
    return f"{scene}-N{level}-{method}{suffix}"


def _vertex_targets(sc: Any, levels: Any, limit: int) -> np.ndarray | None:
    """Up to ``limit`` vertices of the welded level-N tessellation (``_tessellator``'s float32
    points, seeded sample), or None when the tessellation would exceed the cap."""
    from ..methods.base import core_tracer_args
    from ..methods.level import per_face_level

    lv = per_face_level(levels, sc.num_faces)
    if int(np.sum(lv.astype(np.int64) ** 2)) > VERTEX_FAMILY_MAX_TRIANGLES:
        return None
    v = _tessellator().tessellate(**core_tracer_args(sc, lv), threads=2)["vertices"]
    v = v.astype(np.float64)
    if len(v) > limit:
        v = v[np.random.default_rng(11).choice(len(v), limit, replace=False)]
    return v


def _levels(level: int | str, num_faces: int, scene: str) -> Any:
    if level != "random":
        return int(level)
    seed = sum(map(ord, scene))
    return np.random.default_rng(seed).integers(1, RANDOM_N_MAX + 1, num_faces).astype(np.int32)


def _chunk_rays(origin: np.ndarray, k: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    d = np.random.default_rng([7, k]).normal(size=(n, 3))
    return np.broadcast_to(origin, (n, 3)).copy(), d


def _write(path: Path, data: dict[str, Any]) -> None:
    write_text_atomic(path, json.dumps(data, indent=1))


def run_row(scene_name: str, level: int | str, method_name: str, rays: int, threads: int,
            out: Path, bar: tqdm, family: str = "uniform",
            built: dict[Any, Any] | None = None) -> dict[str, Any]:
    """Trace one row to ``rays`` rays (resuming from its file) and return its totals.
    ``family``: uniform directions, or rays through the level-N grid vertices. ``built``, when
    given, keeps the prepared method between the families of one (scene, N, method): both rows
    then record the one build that answered them (a tree build at N = 1000 takes minutes)."""
    from ..methods.memory import InsufficientMemoryError
    from .api import method, scene

    path = out / f"{row_key(scene_name, level, method_name, family)}.json"
    row = json.loads(path.read_text()) if path.exists() else {}
    base = {"scene": scene_name, "N": str(level), "method": method_name, "rays": 0,
            "misses": 0, "chunks": 0, "trace_s": 0.0, "build_s": 0.0, "status": "ok",
            "threads": threads, "chunk": CHUNK, "family": family, "target": rays}
    code = code_fingerprint(method_name, family)
    if row and row.get("code") != code:
        row = {}  # traced by other code: its counts say nothing about this code
    row = {**base, "code": code, **row}
    if row["status"] != "ok" or row["rays"] >= rays or row.get("complete_for") == rays:
        bar.update(rays)
        return row
    requested = rays
    sc = scene(scene_name)
    check_closed(sc, scene_name)
    levels = _levels(level, sc.num_faces, scene_name)
    targets = None
    if family == "vertices":
        targets = _vertex_targets(sc, levels, rays)
        if targets is None:
            row.update(status="skipped", reason="vertices: tessellation above "
                       f"{VERTEX_FAMILY_MAX_TRIANGLES:,} micro-triangles")
            _write(path, row)
            bar.update(rays)
            return row
        rays = row["target"] = len(targets)
    built = {} if built is None else built
    key = (scene_name, str(level), method_name, threads)
    if key not in built:
        built.clear()  # one prepared method at a time: the next row's may need the memory
        gc.collect()  # ... now, not at the next collection (a build can hold 21 GiB)
        m = method(method_name, N=levels, threads=threads)
        t0 = time.perf_counter()
        try:
            m.prepare(sc)
            built[key] = (m, time.perf_counter() - t0)
        except InsufficientMemoryError as e:  # every method's guard raises a subclass
            built[key] = (e, 0.0)
    m, row["build_s"] = built[key]
    if isinstance(m, InsufficientMemoryError):
        row.update(status="refused", reason=f"memory guard: {m}")
        _write(path, row)
        bar.update(rays)
        return row
    origin = np.asarray(sc.meta["inside_point"], np.float64)
    bar.update(row["rays"])
    while row["rays"] < rays:
        n = min(CHUNK, rays - row["rays"])
        if targets is None:
            o, d = _chunk_rays(origin, row["chunks"], n)
        else:
            d = targets[row["rays"]:row["rays"] + n] - origin
            o = np.broadcast_to(origin, d.shape).copy()
        t1 = time.perf_counter()
        h = m.trace(o, d)
        row["trace_s"] += time.perf_counter() - t1
        row["misses"] += int((~h.hit).sum())
        row["rays"] += n
        row["chunks"] += 1
        if row["rays"] >= rays:
            row["complete_for"] = requested
        _write(path, row)
        bar.update(n)
    return row


def write_table(out: Path, md: Path) -> None:
    """``leaks.md`` from the row files in ``out``."""
    rows = [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))]
    order = {s: i for i, s in enumerate(SCENES)}
    lv = {str(x): i for i, x in enumerate(LEVELS)}
    rows.sort(key=lambda r: (r.get("family", "uniform") != "uniform", order.get(r["scene"], 99),
                             lv.get(r["N"], 99), r["method"]))
    lines = [
        "# Leaks: rays from inside closed scenes that miss",
        "",
        "Written by `dispbench leaks` (harness/leaks.py): rays from each scene's inside point, "
        "in uniform directions (seeded chunks of "
        f"{CHUNK:,}) or through the float32 vertices of the welded level-N tessellation "
        "(`vertices`: all of them, or a seeded sample of `--rays`); `random` is per-face N "
        f"uniform in [1, {RANDOM_N_MAX}]. Expected: 0 "
        "misses everywhere. `pretess` is Embree (robust flag on), whose triangle test is not "
        "watertight at vertices and edges (harness/tools/embree_leak_repro.py): its misses are a "
        "measured property of the baseline. `code` is the fingerprint of the code that traced "
        "the row (harness/leaks.py: code_fingerprint); rows of other code are retraced.",
        "",
        "| rays | scene | N | method | traced | misses | status | build s | trace s | threads "
        "| code |",
        "|---|---|---|---|---:|---:|---|---:|---:|---:|---|",
    ]
    for r in rows:
        status = r["status"] if r["status"] == "ok" else r.get("reason", r["status"])[:60]
        lines.append(f"| {r.get('family', 'uniform')} | {r['scene']} | {r['N']} | "
                     f"{r['method']} | {r['rays']:,} | "
                     f"{r['misses']:,} | {status} | {r['build_s']:.1f} | {r['trace_s']:.1f} | "
                     f"{r['threads']} | {r.get('code', 'unknown')} |")
    write_text_atomic(md, "\n".join(lines) + "\n")


def check_closed(sc: Any, name: str) -> None:
    """Leak rays start inside the scene: refuse an open one (or one without an inside
    point) with the reason, before anything is traced."""
    if not sc.meta.get("closed") or "inside_point" not in sc.meta:
        raise ValueError(f"--scene {name!r}: the leak benchmark needs a closed scene with "
                         f"meta['inside_point'], and {name!r} is "
                         f"{'closed but has no inside point' if sc.meta.get('closed') else 'open'}"
                         f" (closed scenes: {', '.join(SCENES)})")


def _check_args(args: argparse.Namespace) -> None:
    """Every scene, level and method of the command line, before any row runs (no
    ``--method``: ``default_methods()``)."""
    from ..methods import registry
    from ..methods.level import check_level
    from .api import scene

    if args.method is None:
        args.method = default_methods()
    for m in args.method:
        registry.get(m)  # ValueError listing the known methods
    for lv in args.N:
        if lv != "random":
            check_level(lv, name="--N", named=())
    for s in args.scene:
        check_closed(scene(s), s)


def _cmd(args: argparse.Namespace) -> int:
    _check_args(args)
    results = Path(args.results)
    out = results / "leaks"
    out.mkdir(parents=True, exist_ok=True)
    from ..methods.registry import unavailable_reason

    for m in args.method:
        if unavailable_reason(m):
            print(f"leaks: skipping {m}: {unavailable_reason(m)}")
    # families innermost, so the two rows of one (scene, N, method) share its build
    combos = [(s, lv, m, f) for s in args.scene for lv in args.N for m in args.method
              for f in args.family if not unavailable_reason(m)]
    built: dict[Any, Any] = {}
    with tqdm(total=len(combos) * args.rays, unit="ray", unit_scale=True,
              disable=args.quiet) as bar:
        for s, lv, m, f in combos:
            bar.set_description(row_key(s, lv, m, f))
            run_row(s, lv, m, args.rays, args.threads, out, bar, f, built)
            write_table(out, results / "leaks.md")
    return 0


def _level(x: str) -> int | str:
    if x == "random":
        return x
    try:
        return int(x)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--N: an integer level or 'random', got {x!r}") \
            from None


def add_parser(sub: Any) -> None:
    """Register ``dispbench leaks``."""
    s = sub.add_parser("leaks", help="count rays from inside closed scenes that miss "
                                     "(resumable; writes results/leaks.md)")
    s.add_argument("--rays", type=positive_int("--rays"), default=10_000_000,
                   help="rays per row (10^7)")
    s.add_argument("--scene", nargs="+", default=list(SCENES),
                   help=f"closed scenes (default: {' '.join(SCENES)})")
    s.add_argument("--N", nargs="+", type=_level, default=list(LEVELS),
                   help="levels (ints, or 'random' for random per-face N)")
    s.add_argument("--method", nargs="+", default=None,
                   help="methods (default: every method declaring leak_benchmark)")
    s.add_argument("--family", nargs="+", default=list(FAMILIES), choices=FAMILIES,
                   help="uniform directions, and/or rays through the grid vertices")
    s.add_argument("--threads", type=positive_int("--threads", lo=0), default=2,
                   help="threads per method (default: 2; 0: all cores)")
    s.add_argument("--results", default="results", help="results folder (default: results)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    add_plugin_option(s)
    s.set_defaults(fn=_cmd)
