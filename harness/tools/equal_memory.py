"""Image error at equal memory (issue 25, item 3): for each memory budget, each method runs at
the finest uniform level N its memory fits in, and at ``N="screen"`` (per-face levels from the
camera, datasets/screen.py) where that fits; the primary image from the scene's camera is
compared per pixel with a dense reference (``direct`` at ``--ref-N``).

How N is chosen: levels 1, 2, 4, ... up to ``--max-N`` are tried from the finest down; a level
is taken when the method's own memory model fits the budget (``pretess``: ``estimate_bytes``,
its pre-allocation guard; ``hierstore``: its stored grid ``height_bytes`` plus ``hier``'s
node budget; ``hier``: its node budget, ``budget`` x 85 B per micro-triangle at most;
``direct``, ``march``: no per-N storage, so ``--max-N``, which bounds time, not memory), then
the method is built and its measured ``memory_bytes()`` reported beside the model (a row whose
measured bytes exceed the budget says so).

Errors per pixel of the width x height primary image: depth |t - t_ref| / scene size where
both hit, a hit/miss disagreement counted apart (``mismatch``); shading: Lambert
max(0, n . l) with the scene's light (0 for a miss) against the reference's. RMSE and the 99th
percentile over all pixels. It writes a markdown table (``--out``) and ``<out>.csv``.

    python -m dispbench.harness.tools.equal_memory --out results/equal_memory.md \
        [--scene bumpy] [--width 640 --height 480] [--budgets-mib 16,64,256,1024,4096]

A benchmark, never a test: it asserts nothing. Not yet in a suite, and without the figure and
image panels the issue asks for (see the report of issue 25).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

MIB = 2 ** 20
METHODS = ("direct", "hier", "hierstore", "pretess")
FIELDS = ("scene", "budget_mib", "method", "N", "micro_triangles", "model_bytes",
          "measured_bytes", "fits", "build_s", "trace_s", "depth_rmse", "depth_p99",
          "shade_rmse", "shade_p99", "mismatch")


def model_bytes(method: str, levels: np.ndarray, scene: Any) -> int:
    """The method's own memory model at these per-face levels (see the module docstring)."""
    from ...methods.hier.method import PRETESS_BYTES_PER_TRI
    from ...methods.hierstore.method import height_bytes
    from ...methods.pretess.method import estimate_bytes

    tris = int(np.sum(levels.astype(np.int64) ** 2))
    base = scene.memory_bytes()
    if method == "pretess":
        return estimate_bytes(levels, len(scene.vertices))
    nodes = int(0.01 * PRETESS_BYTES_PER_TRI * tris)  # hier's default budget = 1 %
    if method == "hier":
        return base + nodes
    if method == "hierstore":
        return base + nodes + height_bytes(levels)
    return base


def _image(m: Any, rays: Any, light: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h = m.trace(rays)
    p = h.points(rays)
    to_l = light[None, :] - p
    to_l /= np.linalg.norm(to_l, axis=1, keepdims=True)
    n = h.normal
    # Normals are oriented like the base face; shade the side facing the eye.
    n = np.where((np.einsum("ij,ij->i", n, rays.directions) > 0)[:, None], -n, n)
    shade = np.where(h.hit, np.maximum(0.0, np.einsum("ij,ij->i", n, to_l)), 0.0)
    return h.t, h.hit, shade


def measure(scene_name: str, width: int, height: int, budgets: list[float], max_N: int,
            ref_N: int, threads: int) -> list[dict[str, Any]]:
    """One row per budget and method (uniform N, and N="screen" where it fits)."""
    import dispbench as db

    from ...datasets.camera import Camera
    from ...datasets.screen import screen_levels

    sc = db.scene(scene_name)
    cam = Camera(**{k: tuple(v) if isinstance(v, list) else v
                    for k, v in sc.meta["camera"].items()})
    rays = cam.rays(width, height)
    light = np.asarray(sc.meta.get("light", cam.eye), np.float64)
    ref = db.method("direct", N=ref_N, threads=threads)
    ref.prepare(sc)
    t_ref, hit_ref, s_ref = _image(ref, rays, light)
    del ref
    screen = screen_levels(sc, size=(width, height))
    levels_of = {N: np.full(sc.num_faces, N, np.int32)
                 for N in (2 ** k for k in range(int(np.log2(max_N)) + 1))}
    rows = []
    for budget in budgets:
        for method in METHODS:
            cands: list[tuple[str, np.ndarray]] = []
            fit = [N for N, lv in levels_of.items()
                   if model_bytes(method, lv, sc) <= budget * MIB]
            if fit:
                cands.append((str(max(fit)), levels_of[max(fit)]))
            if model_bytes(method, screen, sc) <= budget * MIB:
                cands.append(("screen", screen))
            for label, lv in cands:
                m = db.method(method, N=lv, threads=threads)
                t0 = time.perf_counter()
                try:
                    m.prepare(sc)
                except MemoryError as e:
                    print(f"{method} N={label}: {e}", file=sys.stderr)
                    continue
                build_s = time.perf_counter() - t0
                t0 = time.perf_counter()
                t, hit, s = _image(m, rays, light)
                trace_s = time.perf_counter() - t0
                both = hit & hit_ref
                dz = np.where(both, np.abs(t - t_ref) / sc.size, 0.0)
                ds = np.abs(s - s_ref)
                measured = int(m.memory_bytes())
                rows.append({
                    "scene": sc.name, "budget_mib": budget, "method": method, "N": label,
                    "micro_triangles": int(np.sum(lv.astype(np.int64) ** 2)),
                    "model_bytes": model_bytes(method, lv, sc), "measured_bytes": measured,
                    "fits": measured <= budget * MIB, "build_s": build_s, "trace_s": trace_s,
                    "depth_rmse": float(np.sqrt(np.mean(dz ** 2))),
                    "depth_p99": float(np.percentile(dz, 99)),
                    "shade_rmse": float(np.sqrt(np.mean(ds ** 2))),
                    "shade_p99": float(np.percentile(ds, 99)),
                    "mismatch": float(np.mean(hit != hit_ref))})
                print(f"{budget:g} MiB {method} N={label}: {rows[-1]}", file=sys.stderr)
                del m
    return rows


def report(rows: list[dict[str, Any]], args: argparse.Namespace) -> str:
    """The markdown table."""
    lines = [
        "# Image error at equal memory",
        "",
        f"`python -m dispbench.harness.tools.equal_memory` on {args.scene}, {args.width}x"
        f"{args.height} primary rays from the scene's camera, reference direct at N = "
        f"{args.ref_N}, {args.threads} thread(s), levels up to {args.max_N}; depth error "
        "relative to the scene size; shading Lambert in [0, 1]; one run each, on the machine "
        "as it was.",
        "",
        "| budget MiB | method | N | micro-triangles | model MiB | measured MiB | fits | "
        "build s | trace s | depth RMSE | depth p99 | shade RMSE | shade p99 | hit/miss differ |",
        "|---:|---|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['budget_mib']:g} | {r['method']} | {r['N']} | {r['micro_triangles']:,} | "
            f"{r['model_bytes'] / MIB:.1f} | {r['measured_bytes'] / MIB:.1f} | {r['fits']} | "
            f"{r['build_s']:.2f} | {r['trace_s']:.2f} | {r['depth_rmse']:.2e} | "
            f"{r['depth_p99']:.2e} | {r['shade_rmse']:.3f} | {r['shade_p99']:.3f} | "
            f"{r['mismatch']:.2%} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Measure, print and write the report."""
    from ...datasets.atomic import write_text_atomic

    ap = argparse.ArgumentParser(prog="python -m dispbench.harness.tools.equal_memory",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--scene", default="bumpy")
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--budgets-mib", default="1,4,16,64")
    ap.add_argument("--max-N", type=int, default=256)
    ap.add_argument("--ref-N", type=int, default=1024)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    budgets = [float(b) for b in args.budgets_mib.split(",")]
    rows = measure(args.scene, args.width, args.height, budgets, args.max_N, args.ref_N,
                   args.threads)
    text = report(rows, args)
    print(text)
    if args.out is not None:
        write_text_atomic(args.out, text)
        with open(args.out.with_suffix(".csv"), "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=FIELDS)
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
