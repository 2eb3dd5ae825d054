"""Image error at equal memory (issue 25, item 3): for each memory budget, each method runs at
the finest uniform level N its memory fits in, and at ``N="screen"`` (per-face levels from the
camera, datasets/screen.py) where that fits; the primary image from the scene's camera is
compared per pixel with a dense reference.

Memory model (the method's own, never a table naming methods): a method with
``estimate_bytes(levels)`` returning a dict (the hier family: the kernel's own plan) is
modelled by its ``"stored"`` bytes (a level its plan refuses, ``bad_face`` >= 0, does not
fit); else one declaring ``bytes_per_micro_triangle`` (pretess) by that times the
micro-triangles plus what it holds at level 1 beyond it; else the method stores nothing per N
(direct, march), and its model is ``memory_bytes()`` measured at level 1, the same at every
N. Levels 1, 2, 4, ... are tried from the finest down, up to the finest with at most
``--max-micro`` micro-triangles (which bounds the time: the methods whose memory does not grow
with N run there at every budget); the chosen configuration is built and its measured
``memory_bytes()`` reported beside the model, ``fits`` saying whether the measured bytes are
within the budget. A configuration fitting several budgets is built and traced once, its row
repeated per budget.

Reference: ``--ref-method`` (``direct``) at per-face levels ``--ref-factor`` x the finest
level any candidate uses on that face (the finest uniform level tried, or the screen level
where that is finer), capped at ``--ref-cap``; it is a row of its own (``strategy``
"reference", error 0 by construction). Finer than every candidate, not just as fine: a
reference at the screen levels themselves (as an earlier version had it) gave the screen
strategy an error of 0 by construction on the terrain, whose screen levels are the finest. A
face where the cap stops the reference at a candidate's own level is counted in the report.

Errors per pixel of the width x height primary image: depth |t - t_ref| / scene size where
both hit, a hit/miss disagreement counted apart (``mismatch``); shading: Lambert
max(0, n . l) with the scene's light (0 for a miss) against the reference's. RMSE and the 99th
percentile over all pixels; mean LDR-FLIP of the shading images (``flip``, NVIDIA's
``flip_evaluator`` at its default 67 pixels per degree; NaN where it is not installed).
Shading images (8-bit PNG, ``<out stem>_images/``) are saved for
the reference and for ``--image-methods`` (uniform N) at ``--image-budgets-mib``; the CSV's
``image`` column names them (relative to the CSV). It writes a markdown table (``--out``) and
``<out>.csv``, read by ``harness/figures/plot_equal_memory.py``.

    python -m dispbench.harness.tools.equal_memory --out results/equal_memory.md \
        [--scenes bumpy,pottery,terrain] [--width 640 --height 480] \
        [--size terrain=320x240] [--budgets-mib 16,64,256,1024,4096] [--threads 0]

The paper suite runs it (``tools = ["equal_memory"]``). A benchmark, never a test: it asserts
nothing, it reports.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

MIB = 2 ** 20
SCENES = ("bumpy", "pottery", "terrain")
METHODS = ("direct", "hier", "hierstore", "pretess")
BUDGETS_MIB = (16.0, 64.0, 256.0, 1024.0, 4096.0)
# The terrain's screen levels reach 4,096 by the eye, where direct (the reference) walks about
# 10^4 cells a ray (~10 ms per ray on one loaded core): a quarter of the pixels keeps it to
# minutes.
DEFAULT_SIZES = {"terrain": (320, 240)}
# About 3.4e7 micro-triangles: hier builds them in ~20 s on one loaded core.
MAX_MICRO = 2 ** 25
FIELDS = ("scene", "width", "height", "budget_mib", "method", "strategy", "N", "max_level",
          "micro_triangles", "model", "model_bytes", "measured_bytes", "fits", "build_s",
          "trace_s", "depth_rmse", "depth_p99", "shade_rmse", "shade_p99", "mismatch", "flip",
          "image", "ref_capped_faces")


@dataclass
class Image:
    """One primary image: depth, hit mask and Lambert shading per pixel (row-major)."""

    t: np.ndarray
    hit: np.ndarray
    shade: np.ndarray


def model_bytes(m: Any, levels: np.ndarray, base: int) -> tuple[int | None, str]:
    """(modelled bytes of ``m`` prepared at ``levels``, which model) from the method's own
    declarations (module docstring); ``base`` is ``memory_bytes()`` at level 1 (what it holds
    beyond the per-micro-triangle part). None: its plan refuses the levels."""
    est = getattr(m, "estimate_bytes", None)
    if callable(est):
        r = est(levels)
        if isinstance(r, dict) and "stored" in r:
            if int(r.get("bad_face", -1)) >= 0:
                return None, "estimate_bytes"
            return int(r["stored"]), "estimate_bytes"
    bpt = getattr(type(m), "bytes_per_micro_triangle", None)
    tris = int(np.sum(levels.astype(np.int64) ** 2))
    if bpt is not None:
        # base holds the level-1 micro-triangles too: count them once.
        return int(base + bpt * (tris - len(levels))), "bytes_per_micro_triangle"
    return int(base), "constant"


def reference_levels(num_faces: int, finest_uniform: int, screen: np.ndarray | None,
                     factor: int, cap: int) -> tuple[np.ndarray, int]:
    """(per-face reference levels, faces where the cap leaves the reference no finer than a
    candidate): ``factor`` x the finest level any candidate uses on the face (the finest
    uniform level, or the screen level where finer), at most ``cap``."""
    finest = np.full(num_faces, finest_uniform, np.int64)
    if screen is not None:
        finest = np.maximum(finest, np.asarray(screen, np.int64))
    lv = np.minimum(factor * finest, cap).astype(np.int32)
    return lv, int(np.sum(lv <= finest))


def shade_image(m: Any, rays: Any, light: np.ndarray) -> Image:
    """Trace ``rays`` with ``m``; Lambert shading from a point light, two-sided."""
    h = m.trace(rays)
    p = h.points(rays)
    to_l = light[None, :] - p
    to_l /= np.linalg.norm(to_l, axis=1, keepdims=True)
    n = h.normal
    # Normals are oriented like the base face; shade the side facing the eye.
    n = np.where((np.einsum("ij,ij->i", n, rays.directions) > 0)[:, None], -n, n)
    shade = np.where(h.hit, np.maximum(0.0, np.einsum("ij,ij->i", n, to_l)), 0.0)
    return Image(np.asarray(h.t, np.float64), np.asarray(h.hit, bool), shade)


def _flip(a: np.ndarray, b: np.ndarray, width: int, height: int) -> float:
    """Mean LDR-FLIP of two grey images in [0, 1] (NaN without flip_evaluator)."""
    try:
        import flip_evaluator as flip  # type: ignore[import-not-found]
    except ImportError:
        return math.nan
    ref = np.repeat(a.reshape(height, width, 1), 3, axis=2).astype(np.float32)
    test = np.repeat(b.reshape(height, width, 1), 3, axis=2).astype(np.float32)
    # The error map's colour map is not wanted: only the mean.
    _, mean, _ = flip.evaluate(ref, test, "LDR", applyMagma=False)
    return float(mean)


def errors(img: Image, ref: Image, size: float, width: int, height: int) -> dict[str, float]:
    """Depth and shading error of ``img`` against ``ref`` (module docstring)."""
    both = img.hit & ref.hit
    dz = np.zeros(len(both))
    dz[both] = np.abs(img.t[both] - ref.t[both]) / size
    ds = np.abs(img.shade - ref.shade)
    return {"depth_rmse": float(np.sqrt(np.mean(dz ** 2))),
            "depth_p99": float(np.percentile(dz, 99)),
            "shade_rmse": float(np.sqrt(np.mean(ds ** 2))),
            "shade_p99": float(np.percentile(ds, 99)),
            "mismatch": float(np.mean(img.hit != ref.hit)),
            "flip": _flip(ref.shade, img.shade, width, height)}


def save_png(path: Path, shade: np.ndarray, width: int, height: int) -> None:
    """An 8-bit grey PNG of a shading image in [0, 1]."""
    from PIL import Image as PILImage

    path.parent.mkdir(parents=True, exist_ok=True)
    u8 = np.clip(np.rint(shade.reshape(height, width) * 255), 0, 255).astype(np.uint8)
    PILImage.fromarray(u8, "L").save(path, optimize=True)


def uniform_levels(num_faces: int, max_micro: int) -> list[int]:
    """Powers of two from 1 to the finest with at most ``max_micro`` micro-triangles."""
    out = [1]
    while num_faces * (2 * out[-1]) ** 2 <= max_micro:
        out.append(2 * out[-1])
    return out


def measure_scene(scene_name: str, width: int, height: int, budgets: Sequence[float],
                  methods: Sequence[str], max_micro: int, ref_method: str, ref_factor: int,
                  ref_cap: int, screen: bool, threads: int, image_dir: Path | None,
                  image_budgets: Sequence[float], image_methods: Sequence[str]
                  ) -> list[dict[str, Any]]:
    """The reference row, then one row per budget, method and strategy that fits."""
    import dispbench as db

    from ...datasets.camera import Camera
    from ...datasets.screen import screen_levels

    sc = db.scene(scene_name)
    cam = Camera(**{k: tuple(v) if isinstance(v, list) else v
                    for k, v in sc.meta["camera"].items()})
    rays = cam.rays(width, height)
    light = np.asarray(sc.meta.get("light", cam.eye), np.float64)
    F = sc.num_faces
    Ns = uniform_levels(F, max_micro)
    scr = screen_levels(sc, size=(width, height)) if screen else None
    ref_lv, capped = reference_levels(F, Ns[-1], scr, ref_factor, ref_cap)
    stem = sc.name
    common = {"scene": sc.name, "width": width, "height": height}

    def run(method: str, lv: np.ndarray) -> tuple[Any, Image, float, float]:
        m = db.method(method, N=lv, threads=threads)
        t0 = time.perf_counter()
        m.prepare(sc)
        build_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        img = shade_image(m, rays, light)
        return m, img, build_s, time.perf_counter() - t0

    print(f"{sc.name}: reference {ref_method} at levels {ref_lv.min()}..{ref_lv.max()}"
          f" ({capped} of {F} faces capped at a candidate's own level)", file=sys.stderr)
    m, ref, build_s, trace_s = run(ref_method, ref_lv)
    ref_row = {**common, "budget_mib": math.nan, "method": ref_method, "strategy": "reference",
               "N": "reference", "max_level": int(ref_lv.max()),
               "micro_triangles": int(np.sum(ref_lv.astype(np.int64) ** 2)), "model": "",
               "model_bytes": math.nan, "measured_bytes": int(m.memory_bytes()),
               "fits": True, "build_s": build_s, "trace_s": trace_s,
               **errors(ref, ref, sc.size, width, height), "image": "",
               "ref_capped_faces": capped}
    del m
    if image_dir is not None:
        p = image_dir / f"{stem}_reference.png"
        save_png(p, ref.shade, width, height)
        ref_row["image"] = f"{image_dir.name}/{p.name}"
    rows = [ref_row]
    done: dict[tuple[str, str], dict[str, Any]] = {}
    for method in methods:
        probe = db.method(method, N=1, threads=threads)
        probe.prepare(sc)
        base = int(probe.memory_bytes())
        del probe
        cands: list[tuple[str, str, np.ndarray]] = [
            ("uniform", str(N), np.full(F, N, np.int32)) for N in Ns]
        if scr is not None:
            cands.append(("screen", "screen", scr))
        models = {label: model_bytes(db.method(method, N=lv, threads=threads), lv, base)
                  for _, label, lv in cands}
        for budget in budgets:
            fit = [c for c in cands if c[0] == "uniform" and models[c[1]][0] is not None
                   and models[c[1]][0] <= budget * MIB]
            chosen = fit[-1:] + [c for c in cands if c[0] == "screen" and models[c[1]][0]
                                 is not None and models[c[1]][0] <= budget * MIB]
            for strategy, label, lv in chosen:
                key = (method, label)
                if key not in done:
                    try:
                        m, img, build_s, trace_s = run(method, lv)
                    except MemoryError as e:
                        print(f"{method} N={label}: {e}", file=sys.stderr)
                        continue
                    done[key] = {
                        "method": method, "strategy": strategy, "N": label,
                        "max_level": int(lv.max()),
                        "micro_triangles": int(np.sum(lv.astype(np.int64) ** 2)),
                        "model": models[label][1], "model_bytes": models[label][0],
                        "measured_bytes": int(m.memory_bytes()), "build_s": build_s,
                        "trace_s": trace_s, **errors(img, ref, sc.size, width, height),
                        "_img": img}
                    del m
                r = done[key]
                row = {**common, "budget_mib": budget,
                       **{k: v for k, v in r.items() if k != "_img"},
                       "fits": r["measured_bytes"] <= budget * MIB, "image": ""}
                if image_dir is not None and budget in image_budgets and \
                        method in image_methods and strategy == "uniform":
                    p = image_dir / f"{stem}_{method}_N{label}_{budget:g}MiB.png"
                    save_png(p, r["_img"].shade, width, height)
                    row["image"] = f"{image_dir.name}/{p.name}"
                rows.append(row)
                print(f"{sc.name} {budget:g} MiB {method} N={label}: shade RMSE "
                      f"{row['shade_rmse']:.4f}, {row['measured_bytes'] / MIB:.1f} MiB "
                      f"(model {row['model_bytes'] / MIB:.1f})", file=sys.stderr)
    return rows


def report(rows: list[dict[str, Any]], args: argparse.Namespace, seconds: float) -> str:
    """The markdown table."""
    from ..environment import machine
    from ..runner import code_label
    from ..units import human_bytes

    mach = machine()

    lines = [
        "# Image error at equal memory",
        "",
        f"`python -m dispbench.harness.tools.equal_memory {' '.join(args.argv)}`: primary "
        f"rays from each scene's camera, Lambert shading with its light, reference "
        f"{args.ref_method} at {args.ref_factor} x the finest level a candidate uses on each "
        f"face (uniform or screen), at most {args.ref_cap}; uniform levels up to "
        f"{args.max_micro:,} micro-triangles; {args.threads} thread(s) (0: all cores); "
        f"machine {mach['host']}, {mach['cpu']}, {mach['cores']} cores; {code_label()}; "
        "depth error relative to the scene size; shading in [0, 1]; one run each, on the "
        "machine as it was "
        f"({seconds:.0f} s in all). `fits`: measured bytes within the budget.",
        "",
        "| scene | size | budget | method | N | micro-triangles | model | model bytes | "
        "measured bytes | fits | build s | trace s | depth RMSE | depth p99 | shade RMSE | "
        "shade p99 | FLIP | hit/miss differ |",
        "|---|---|---:|---|---|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        budget = "-" if r["strategy"] == "reference" else f"{r['budget_mib']:g} MiB"
        model = "-" if r["strategy"] == "reference" else human_bytes(r["model_bytes"])
        n = r["N"] if r["strategy"] != "reference" else f"reference (<= {r['max_level']})"
        if r["strategy"] == "reference" and r.get("ref_capped_faces"):
            n += f", {r['ref_capped_faces']} faces only as fine as a candidate (cap)"
        if r["strategy"] == "screen":
            n = f"screen (<= {r['max_level']})"
        lines.append(
            f"| {r['scene']} | {r['width']}x{r['height']} | {budget} | {r['method']} | {n} | "
            f"{r['micro_triangles']:,} | {r['model'] or '-'} | {model} | "
            f"{human_bytes(r['measured_bytes'])} | {r['fits']} | {r['build_s']:.2f} | "
            f"{r['trace_s']:.2f} | {r['depth_rmse']:.2e} | {r['depth_p99']:.2e} | "
            f"{r['shade_rmse']:.4f} | {r['shade_p99']:.4f} | {r['flip']:.4f} | "
            f"{r['mismatch']:.2%} |")
    return "\n".join(lines) + "\n"


def _sizes(args: argparse.Namespace) -> dict[str, tuple[int, int]]:
    out = dict(DEFAULT_SIZES)
    for spec in args.size:
        try:
            name, wh = spec.split("=")
            w, h = (int(x) for x in wh.lower().split("x"))
        except ValueError:
            raise ValueError(f"--size: expected SCENE=WxH, got {spec!r}") from None
        if w < 1 or h < 1:
            raise ValueError(f"--size: width and height must be >= 1, got {spec!r}")
        out[name] = (w, h)
    return out


def _floats(name: str, text: str) -> list[float]:
    try:
        vals = [float(b) for b in text.split(",") if b]
    except ValueError:
        raise ValueError(f"{name}: expected comma-separated numbers, got {text!r}") from None
    if not vals or not all(v > 0 and math.isfinite(v) for v in vals):
        raise ValueError(f"{name}: expected positive numbers, got {text!r}")
    return vals


def main(argv: list[str] | None = None) -> int:
    """Measure, print and write the report and CSV (and the images beside them)."""
    from ...datasets.atomic import write_text_atomic

    argv = sys.argv[1:] if argv is None else list(argv)
    ap = argparse.ArgumentParser(prog="python -m dispbench.harness.tools.equal_memory",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--size", action="append", default=[],
                    help="SCENE=WxH: another image size for one scene (repeatable; default "
                    + ", ".join(f"{k}={w}x{h}" for k, (w, h) in DEFAULT_SIZES.items()) + ")")
    ap.add_argument("--budgets-mib", default=",".join(f"{b:g}" for b in BUDGETS_MIB))
    ap.add_argument("--max-micro", type=int, default=MAX_MICRO)
    ap.add_argument("--ref-method", default="direct")
    ap.add_argument("--ref-factor", type=int, default=2)
    ap.add_argument("--ref-cap", type=int, default=8192)
    ap.add_argument("--no-screen", action="store_true", help="uniform levels only")
    ap.add_argument("--image-budgets-mib", default="16,1024")
    ap.add_argument("--image-methods", default="pretess,hierstore")
    ap.add_argument("--threads", type=int, default=0, help="0: all cores")
    args = ap.parse_args(argv)
    args.argv = argv
    budgets = _floats("--budgets-mib", args.budgets_mib)
    image_budgets = _floats("--image-budgets-mib", args.image_budgets_mib)
    sizes = _sizes(args)
    if args.max_micro < 1 or args.ref_factor < 1 or args.ref_cap < 1:
        raise ValueError("--max-micro, --ref-factor, --ref-cap: must be >= 1, got "
                         f"{args.max_micro}, {args.ref_factor}, {args.ref_cap}")
    image_dir = None if args.out is None else \
        args.out.parent / f"{args.out.stem}_images"
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for name in [s for s in args.scenes.split(",") if s]:
        w, h = sizes.get(name, (args.width, args.height))
        rows += measure_scene(name, w, h, budgets, [m for m in args.methods.split(",") if m],
                              args.max_micro, args.ref_method, args.ref_factor, args.ref_cap,
                              not args.no_screen, args.threads, image_dir, image_budgets,
                              args.image_methods.split(","))
    text = report(rows, args, time.perf_counter() - t0)
    print(text)
    if args.out is not None:
        write_text_atomic(args.out, text)
        with open(args.out.with_suffix(".csv"), "w", newline="") as fh:
            w_ = csv.DictWriter(fh, fieldnames=FIELDS)
            w_.writeheader()
            w_.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
