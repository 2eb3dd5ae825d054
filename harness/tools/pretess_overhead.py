"""pretess beside embreex's bare ``EmbreeScene.run``: what the baseline's wrapper costs.

Every speed verdict of the harness is a ratio to ``pretess``, so pretess must cost what a
renderer that pre-tessellates pays: Embree's traversal and a cheap decode of the hit into base
terms. This tool measures, in one process, on the same rays and the same float32 triangles
(``_pretess.tessellate``, the welded level-N micro-surface in world coordinates):

- bare: ``EmbreeScene(robust=True).run(origins_f32, dirs_f32, output=1)`` on those triangles,
  the rays rounded to float32 beforehand (untimed); with 2 threads, two Python threads each run
  one half (embreex releases the GIL);
- pretess: ``db.method("pretess", N=N, threads=T)`` (the default, ``refine_t=True``), its trace
  time as the harness records it, the wall time of ``trace`` less its ``stats["refine_s"]``
  (docs/timing.md), and the refinement's time apart;
- pretess with ``refine_t=False`` (no refinement, no double points stored): the same trace
  code, whose CPU time is the default's trace CPU time (the CPU ratio is read on it).

Each is the best of ``--repeats`` calls, interleaved (bare, pretess, pretess without
refinement, repeated) so that a load spike on the machine hits all three alike, and each timed
call follows an untimed call of the same configuration, so that each is timed with its own
data in the caches rather than the previous configuration's. A breakdown of
one pretess pass at 1 thread (ray conversion in C++, embreex's run, the C++ decode, the rest)
gives ns per ray per part. The goals suite runs it (``tools = ["pretess_overhead"]`` in
harness/suites/goals.toml) and it writes ``<results>/pretess_overhead.md``; run it alone with

    python -m dispbench.harness.tools.pretess_overhead --out results/goals/pretess_overhead.md

It is a benchmark, never a test: it asserts nothing, it reports.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

# (scene, N, ray set, ray-set parameters): issue 26's cases.
CASES: tuple[tuple[str, int, str, dict[str, Any]], ...] = (
    ("icosphere", 64, "primary", {"width": 256, "height": 256}),
    ("icosphere", 64, "random", {"count": 65536}),
    ("icosphere", 256, "primary", {"width": 256, "height": 256}),
    ("icosphere", 256, "random", {"count": 65536}),
    ("bumpy", 64, "primary", {"width": 128, "height": 128}),
    ("bumpy", 64, "random", {"count": 65536}),
)
THREADS = (1, 2)
# The goal: pretess's trace within this factor of the bare run.
GOAL = 1.15


def bare_scene(scene: Any, N: int) -> Any:
    """embreex's scene of the world float32 triangles of the level-N micro-surface."""
    import embreex.mesh_construction as emc
    import embreex.rtcore_scene as ers

    from ...methods.base import core_tracer_args, per_face_level
    from ...methods.pretess import _pretess

    tess = _pretess.tessellate(**core_tracer_args(scene, per_face_level(N, scene.num_faces)),
                               threads=0)
    es = ers.EmbreeScene(robust=True)
    emc.TriangleMesh(es, tess["vertices"], tess["indices"])
    es.run(np.zeros((1, 3), np.float32), np.array([[0.0, 0.0, 1.0]], np.float32))  # BVH build
    return es


def _clocks() -> np.ndarray:
    """(wall, process CPU) seconds now."""
    return np.array([time.perf_counter(), time.process_time()])


def bare_run(es: Any, o32: np.ndarray, d32: np.ndarray, threads: int) -> np.ndarray:
    """(wall, CPU) seconds of the bare run over ``threads`` Python threads (one contiguous
    share each)."""
    if threads == 1:
        t0 = _clocks()
        es.run(o32, d32, output=1)
        return _clocks() - t0
    cuts = np.linspace(0, len(o32), threads + 1).astype(int)
    pool = [threading.Thread(target=es.run, args=(o32[a:b], d32[a:b]), kwargs={"output": 1})
            for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    t0 = _clocks()
    for th in pool:
        th.start()
    for th in pool:
        th.join()
    return _clocks() - t0


def pretess_run(m: Any, rays: Any) -> tuple[np.ndarray, float]:
    """((wall, CPU) seconds of one trace call less its ``stats["refine_s"]`` (the trace time
    the harness records), refine wall seconds). The CPU figure is exact only without
    refinement (refine_t=False: the same trace code with no refine step); with it, the
    refinement's wall time is subtracted from both clocks."""
    t0 = _clocks()
    h = m.trace(rays)
    spent = _clocks() - t0
    refine = float(h.stats.get("refine_s", 0.0))
    return spent - refine, refine


def breakdown(m: Any, rays: Any, repeats: int) -> dict[str, float]:
    """ns per ray of the parts of one pretess pass at 1 thread, best of ``repeats``: ray
    conversion (C++), embreex's run, the decode (C++), the whole pass, and the refinement;
    the steps of ``Pretess._pass`` (chunk by chunk) timed one by one."""
    from ...methods.pretess.method import CHUNK_RAYS, TFAR_MARGIN, _Out

    core, run = m._core, m._embree.run
    o, d = rays.origins, rays.directions
    t0, t1 = np.ascontiguousarray(rays.t_min, np.float64), np.ascontiguousarray(rays.t_max)
    n = len(rays)
    best: dict[str, float] = {}
    clock = time.thread_time  # one thread: its CPU time, robust to a loaded machine
    for _ in range(repeats):
        parts = dict.fromkeys(("convert", "embree", "decode"), 0.0)
        a = clock()
        out = _Out(n)
        c = min(n, CHUNK_RAYS)
        o32, d32 = np.empty((c, 3), np.float32), np.empty((c, 3), np.float32)
        tfar, s, ks = np.empty(c, np.float32), np.empty(c), np.empty(c)
        for b in range(0, n, CHUNK_RAYS):
            e = min(n, b + CHUNK_RAYS)
            if e - b < c:
                c = e - b
                o32, d32, tfar, s, ks = o32[:c], d32[:c], tfar[:c], s[:c], ks[:c]
            w = clock()
            core.rays(o[b:e], d[b:e], t0[b:e], t1[b:e], TFAR_MARGIN, True, 1, o32, d32, tfar,
                      s, ks)
            x = clock()
            h = run(o32, d32, dists=tfar, output=1)
            y = clock()
            core.decode(b, h["primID"], h["u"], h["v"], h["Ng"], tfar, s, ks, t0, t1,
                        out.t, out.prim, out.bary, out.normal, out.micro, out.below, False)
            z = clock()
            parts["convert"] += x - w
            parts["embree"] += y - x
            parts["decode"] += z - y
        parts["pass"] = clock() - a
        x = clock()
        core.refine(out.micro, o, d, t0, t1, 1, out.t, out.prim, out.bary, out.normal,
                    out.below)
        parts["refine"] = clock() - x
        for k, v in parts.items():
            best[k] = min(best.get(k, np.inf), v)
    return {k: 1e9 * v / n for k, v in best.items()}


def measure(repeats: int = 7, cases: tuple = CASES, threads: tuple[int, ...] = THREADS
            ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Rows of the comparison and of the 1-thread breakdown."""
    import dispbench as db

    rows, parts = [], []
    for scene_name, N, rs_name, rs_params in cases:
        scene = db.scene(scene_name)
        rays = db.rays(rs_name, scene, **rs_params)
        o32 = np.ascontiguousarray(rays.origins, np.float32)
        d32 = np.ascontiguousarray(rays.directions, np.float32)
        es = bare_scene(scene, N)
        for th in threads:
            exact = db.method("pretess", N=N, threads=th)
            exact.prepare(scene)
            fast = db.method("pretess", N=N, threads=th, refine_t=False)
            fast.prepare(scene)
            for m in (exact, fast):
                m.trace(rays)  # warm-up
            bare_run(es, o32, d32, th)
            inf = np.array([np.inf, np.inf])
            best: dict[str, Any] = {"bare": inf, "pretess": inf, "refine": np.inf, "fast": inf}
            paired: list[float] = []  # each round's CPU ratio, fast / bare
            # Each timed call follows an untimed call of the same configuration: the three
            # use two Embree scenes and the refinement's points, so a call right after another
            # configuration starts with the other's data in the caches (measured: the bare
            # run 4-8 % slower after pretess than after itself, pretess 4 % slower after the
            # refining pretess); each is timed in its own steady state, the three still
            # interleaved so that a load spike hits all alike.
            for _ in range(repeats):
                bare_run(es, o32, d32, th)
                b = bare_run(es, o32, d32, th)
                best["bare"] = np.minimum(best["bare"], b)
                exact.trace(rays)
                tr, rf = pretess_run(exact, rays)
                best["pretess"] = np.minimum(best["pretess"], tr)
                best["refine"] = min(best["refine"], rf)
                fast.trace(rays)
                f = pretess_run(fast, rays)[0]
                best["fast"] = np.minimum(best["fast"], f)
                paired.append(float(f[1] / b[1]))
            n = len(rays)
            rows.append({"scene": scene_name, "N": N, "rays": rays_label(rs_name, rs_params),
                         "threads": th, "n": n, "paired": paired, **best})
            if th == 1:
                parts.append({"scene": scene_name, "N": N,
                              "rays": rays_label(rs_name, rs_params),
                              **breakdown(exact, rays, repeats)})
            del exact, fast
    return rows, parts


def rays_label(name: str, params: dict[str, Any]) -> str:
    """'primary 256x256' or 'random 65536'."""
    if name == "primary":
        return f"primary {params['width']}x{params['height']}"
    return f"{name} {params.get('count', '')}".strip()


def report(rows: list[dict[str, Any]], parts: list[dict[str, Any]], repeats: int) -> str:
    """The markdown report."""
    from ..environment import machine
    from ..runner import code_label

    mach = machine()
    mr = lambda n, s: f"{n / s / 1e6:.2f}"  # noqa: E731
    lines = [
        "# pretess against embreex's bare run (issue 26)",
        "",
        "Same process, same rays, same float32 micro-triangles; best of "
        f"{repeats} interleaved calls each, every timed call right after an untimed call of "
        "the same configuration (its own data in the caches); "
        f"machine {mach['host']}, {mach['cpu']}, "
        f"{mach['cores']} cores (shared: other jobs may run), {code_label()}. bare = "
        "`EmbreeScene(robust=True).run(o32, d32, output=1)` (rays in float32 beforehand, "
        "untimed; with 2 threads two Python threads each run half). pretess = "
        "`db.method(\"pretess\", N=N, threads=T)` (refine_t=True, the default), its trace "
        "time as the harness records it (trace less `stats[\"refine_s\"]`, docs/timing.md), "
        "answering in base terms (base face, base barycentrics, unit normal, t in double); "
        "its refinement apart; `refine_t=False` stores no double points. ratio = pretess "
        f"trace / bare; goal <= {GOAL:.2f}.",
        "",
        "Two clocks: wall (what the harness records) and the process's CPU time (all "
        "threads; robust to other jobs on a shared machine, where wall times of a few ms "
        "swing by 2x). The CPU ratio is read on `refine_t=False` (the same trace code as the "
        "default without the refine step, so its CPU time is the default's trace CPU time); "
        "the goal is judged on it when the machine is shared. Best and best can pair a "
        "lucky call of one with an unlucky call of the other; so each round's CPU ratio "
        "(pretess's call over the bare call just before it) is kept too, and the goal is "
        "judged on their median, with their range beside it (a verdict within that range "
        "of the goal is not one).",
        "",
        "| scene | N | rays | threads | bare Mrays/s (wall) | pretess Mrays/s (wall, trace "
        "less refine_s) | ratio wall | pretess refine_t=False Mrays/s (wall) | bare CPU ms | "
        "pretess trace CPU ms | ratio CPU (best / best) | ratio CPU, median of rounds "
        "(range) | goal met (median) | refine wall ns/ray |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for r in rows:
        bw, bc = r["bare"]
        pw = r["pretess"][0]
        fw, fc = r["fast"]
        pr = np.asarray(r["paired"])
        med = float(np.median(pr))
        verdict = "yes" if med <= GOAL else "no"
        if pr.min() <= GOAL < pr.max():
            verdict += " (range spans the goal)"
        lines.append(
            f"| {r['scene']} | {r['N']} | {r['rays']} | {r['threads']} | "
            f"{mr(r['n'], bw)} | {mr(r['n'], pw)} | {pw / bw:.3f} | {mr(r['n'], fw)} | "
            f"{1e3 * bc:.2f} | {1e3 * fc:.2f} | {fc / bc:.3f} | "
            f"{med:.3f} ({pr.min():.3f}-{pr.max():.3f}) | {verdict} | "
            f"{1e9 * r['refine'] / r['n']:.0f} |")
    lines += [
        "",
        "## Where one pretess pass spends its time (1 thread, CPU ns per ray, best of "
        f"{repeats})",
        "",
        "convert: double rays to float32 rays in the frame (C++); embree: embreex's run; "
        "decode: Embree's primID, u, v, Ng, t to base terms (C++, arithmetic on the grid "
        "index); rest: numpy allocation and Python around them; refine: the optional double "
        "refinement on the stored points.",
        "",
        "| scene | N | rays | convert | embree | decode | rest | pass | refine |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for p in parts:
        rest = p["pass"] - p["convert"] - p["embree"] - p["decode"]
        lines.append(f"| {p['scene']} | {p['N']} | {p['rays']} | {p['convert']:.1f} | "
                     f"{p['embree']:.1f} | {p['decode']:.1f} | {rest:.1f} | {p['pass']:.1f} | "
                     f"{p['refine']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Measure and write the report (``--out``), printing it too."""
    from ...datasets.atomic import write_text_atomic

    ap = argparse.ArgumentParser(prog="python -m dispbench.harness.tools.pretess_overhead",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="markdown file to write (default: print only)")
    ap.add_argument("--repeats", type=int, default=7, help="timed calls of each (best of)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        raise SystemExit(f"--repeats: must be >= 1, got {args.repeats}")
    rows, parts = measure(args.repeats)
    text = report(rows, parts, args.repeats)
    print(text)
    if args.out is not None:
        write_text_atomic(args.out, text)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
