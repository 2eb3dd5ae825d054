"""Edit latency: how long from "the displacement changed" to "the next trace is correct", per
method (issue 25).

For each case (scene, N, rays) and each edit, a prepared method is moved to the edited scene
with ``Method.update(scene, faces)`` and traced once. Measured, per method and edit, in one
process, on the machine as it is (no repeats: an edit happens once):

- ``scene_s``: making the edited scene with ``Scene.edited`` (per-face bounds computed by the
  C++ evaluators on the faces the edit can change only): paid once per edit whatever the
  method; ``scene_full_s``: the same scene built afresh (every face's bounds), for comparison;
- ``update_s``: ``m.update(edited, faces)`` (wall), with ``faces`` from
  ``Scene.faces_touched_by(rect)`` for a texture rectangle and all faces otherwise; this
  includes update's own check of the named faces against the two programs;
- ``first_trace_s``: the first ``trace`` after it (wall; pretess's double refinement
  included);
- ``prepare_s``: a fresh ``prepare`` on the edited scene (what a method without an update pays);
- ``same``: whether the updated method's hits equal the fresh one's bitwise (they must).

Edits: ``amplitude`` (the whole displacement scaled by 1.1: every face), ``seed`` (every noise
node's seed + 1, where the scene has noise), ``texture 1 % / 10 % / 100 %`` (a square of that
share of the image's uv area at a seeded place, texels replaced, where the scene has a
texture). It writes ``<out>`` (markdown) and ``<out>.csv`` (one row per method and edit, read
by ``harness/figures/plot_edit.py``). The default suite runs the small slice
(``tools = ["edit"]``), the paper suite the full table (``tools = ["edit_full"]``); alone:

    python -m dispbench.harness.tools.edit --out results/edit.md [--full]

It is a benchmark, never a test: it asserts nothing, it reports.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FRACTIONS = (0.01, 0.1, 1.0)
EDIT_SEED = 25
FIELDS = ("scene", "N", "rays", "method", "threads", "edit", "fraction", "faces",
          "faces_share", "scene_s", "scene_full_s", "update_s", "first_trace_s", "prepare_s",
          "same")


@dataclass
class Case:
    """One scene at one level, with the methods timed on it and its rays."""

    scene: str
    params: dict[str, Any]
    N: Any                      # a level: an int, or "per-face" (the scene's meta["N_per_face"])
    rays: tuple[str, dict[str, Any]]
    methods: tuple[str, ...]
    texture: bool = False       # give the scene a seeded texture (its own uv)
    texels: int = 256           # of that texture, a side
    method_params: dict[str, dict[str, Any]] = field(default_factory=dict)


ALL = ("direct", "hier", "hierstore", "cache", "pretess", "march", "embree")
# The default suite's slice: under a minute on 2 loaded cores.
SMALL: tuple[Case, ...] = (
    Case("icosphere", {"subdivisions": 2}, 32, ("primary", {"width": 96, "height": 96}),
         ("direct", "hier", "hierstore", "cache", "pretess", "march")),
    Case("mesh", {}, 16, ("primary", {"width": 96, "height": 96}),
         ("direct", "hier", "hierstore", "cache", "pretess", "march"), texture=True),
)
# The paper suite's table: the icosphere, bumpy, a textured own mesh (the shipped torus) and
# the terrain at its per-face levels.
FULL: tuple[Case, ...] = (
    Case("icosphere", {}, 64, ("primary", {"width": 160, "height": 160}), ALL),
    Case("bumpy", {}, 64, ("primary", {"width": 160, "height": 160}), ALL),
    Case("mesh", {}, 32, ("primary", {"width": 160, "height": 160}), ALL, texture=True),
    # No cache on the terrain: one face at its finest level (3,162) takes 499 MB, over the
    # cache's default budget per thread, and the cache refuses such a budget at prepare.
    Case("terrain", {}, "per-face", ("primary", {"width": 160, "height": 120}),
         ("direct", "hier", "hierstore", "pretess")),
)


def _texture_image(n: int = 256) -> np.ndarray:
    rng = np.random.default_rng(EDIT_SEED)
    y, x = np.mgrid[0:n, 0:n] / n
    return 0.5 + 0.3 * np.sin(12 * x) * np.cos(9 * y) + 0.2 * rng.random((n, n))


def _rebuilt(base: Any, spec: dict[str, Any]) -> Any:
    from ...datasets import Scene

    return Scene(base.vertices, base.faces, base.normals, displacement=spec, uv=base.uv,
                 name=base.name + "-edit", meta=base.meta)


def _map_nodes(spec: dict[str, Any], kind: str, fn: Callable[[dict[str, Any]], dict[str, Any]]
               ) -> tuple[dict[str, Any], int]:
    """``spec`` with every node of type ``kind`` replaced by ``fn(node)``; and their count."""
    from ...datasets.displacement import SPEC_TYPES

    count = 0

    def walk(s: dict[str, Any]) -> dict[str, Any]:
        nonlocal count
        s = dict(s)
        st = SPEC_TYPES[s["type"]]
        for key in st.children:
            s[key] = [walk(c) for c in s[key]] if st.list_children else walk(s[key])
        if s["type"] == kind:
            count += 1
            s = fn(s)
        return s
    return walk(spec), count


def _rect(fraction: float, rng: np.random.Generator) -> tuple[float, float, float, float]:
    side = float(np.sqrt(fraction))
    u0, v0 = (rng.uniform(0, 1 - side, 2) if side < 1 else (0.0, 0.0))
    return (float(u0), float(v0), float(u0) + side, float(v0) + side)


def edits(base: Any) -> list[tuple[str, float, dict[str, Any], Callable[[Any], Any]]]:
    """(edit name, edited uv fraction or 1, the edited spec, faces(A)) for the scene
    ``base``; A is ``base`` with its displacement under a unit scale (so that the amplitude
    edit changes one parameter), and faces(A) the faces to name (None: all)."""
    from ...datasets.edits import edit_texture

    spec = base.displacement
    out: list[tuple[str, float, dict[str, Any], Callable[[Any], Any]]] = []
    out.append(("amplitude", 1.0, {"type": "scale", "factor": 1.1, "of": spec},
                lambda a: None))
    seeded, n = _map_nodes(spec, "noise", lambda s: {**s, "seed": int(s["seed"]) + 1})
    if n:
        out.append(("seed", 1.0, {"type": "scale", "factor": 1.0, "of": seeded},
                    lambda a: None))
    _, ntex = _map_nodes(spec, "texture", lambda s: s)
    if ntex:
        rng = np.random.default_rng(EDIT_SEED)
        for frac in FRACTIONS:
            rect = _rect(frac, rng)
            edited = edit_texture(spec, rect, lambda b: 1.0 - b)
            out.append((f"texture {frac:.0%}", frac,
                        {"type": "scale", "factor": 1.0, "of": edited},
                        lambda a, r=rect: a.faces_touched_by(r)))
    return out


def case_scene(case: Case) -> Any:
    """The case's scene, with a seeded texture added (on its own uv) when asked."""
    from ...datasets import make_scene

    sc = make_scene(case.scene, **case.params)
    if case.texture:
        tex = {"type": "texture", "image": _texture_image(case.texels),
               "amplitude": 0.05 * sc.size,
               "offset": 0.0, "wrap": "repeat"}
        spec = tex if sc.displacement["type"] == "constant" else {
            "type": "sum", "terms": [sc.displacement, tex]}
        sc = _rebuilt(sc, spec)
        sc.name = f"{case.scene}+texture"
    return sc


def _same(a: Any, b: Any) -> bool:
    from ..testing import _same_hits

    return _same_hits(a, b, counters=False) is None


def measure(cases: tuple[Case, ...], threads: int, verify: bool = True,
            log: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """One row per case, method and edit."""
    import dispbench as db

    from ...methods import registry

    rows = []
    for case in cases:
        base = case_scene(case)
        rays = db.rays(case.rays[0], base, **case.rays[1])
        N = case.N
        a = _rebuilt(base, {"type": "scale", "factor": 1.0, "of": base.displacement})
        for name, frac, spec_b, faces_of in edits(base):
            t0 = time.perf_counter()
            b = a.edited(spec_b)
            scene_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            _rebuilt(base, spec_b)
            scene_full_s = time.perf_counter() - t0
            faces = faces_of(a)
            nf = a.num_faces if faces is None else len(faces)
            for mname in case.methods:
                if registry.unavailable_reason(mname):
                    continue
                params = {"N": N, "threads": threads, **case.method_params.get(mname, {})}
                m = db.method(mname, **params)
                try:
                    m.prepare(a)
                except MemoryError as e:
                    log(f"{case.scene} {mname}: {e}")
                    continue
                m.trace(rays)
                try:
                    t0 = time.perf_counter()
                    m.update(b, faces)
                    update_s = time.perf_counter() - t0
                except MemoryError as e:  # a full rebuild beside the old build (pretess)
                    log(f"{case.scene} {mname} {name}: update refused: {e}")
                    continue
                t0 = time.perf_counter()
                got = m.trace(rays)
                first_s = time.perf_counter() - t0
                del m
                fresh = db.method(mname, **params)
                t0 = time.perf_counter()
                fresh.prepare(b)
                prepare_s = time.perf_counter() - t0
                same = _same(got, fresh.trace(rays)) if verify else None
                del fresh
                rows.append({"scene": base.name, "N": N,
                             "rays": f"{case.rays[0]} {len(rays)}", "method": mname,
                             "threads": threads, "edit": name, "fraction": frac, "faces": nf,
                             "faces_share": nf / a.num_faces, "scene_s": scene_s,
                             "scene_full_s": scene_full_s,
                             "update_s": update_s, "first_trace_s": first_s,
                             "prepare_s": prepare_s, "same": same})
                log(f"{base.name} {name:>13} {mname:>9}: update {update_s:.4f} s, first trace "
                    f"{first_s:.4f} s, prepare {prepare_s:.4f} s, same {same}")
    return rows


def report(rows: list[dict[str, Any]], threads: int, full: bool) -> str:
    """The markdown table."""
    from ..runner import code_label

    cpu = platform.processor() or platform.machine()
    lines = [
        "# Edit latency: Method.update then the first trace",
        "",
        f"Measured by `python -m dispbench.harness.tools.edit{' --full' if full else ''}` on "
        f"{platform.node()} ({os.cpu_count()} cores, {cpu}), {code_label()}, {threads} "
        "thread(s), one edit "
        "each (no repeats), on the machine as it was (load not controlled). `scene_s` is "
        "`Scene.edited` (per-face bounds of the faces the edit can change only), paid once "
        "per edit by every method, `scene_full_s` a new Scene with every face's bounds; "
        "`faces` the faces named to `update`; `prepare_s` a fresh build on the "
        "edited scene; `same`: the updated method's hits equal the fresh build's bitwise.",
        "",
        "| scene | N | edit | faces | scene_s | scene_full_s | method | update_s | "
        "first_trace_s | prepare_s | prepare/update | same |",
        "|---|---|---|---:|---:|---:|---|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        ratio = r["prepare_s"] / r["update_s"] if r["update_s"] > 0 else float("inf")
        lines.append(
            f"| {r['scene']} | {r['N']} | {r['edit']} | {r['faces']} ({r['faces_share']:.0%}) "
            f"| {r['scene_s']:.3f} | {r['scene_full_s']:.3f} | {r['method']} | "
            f"{r['update_s']:.4f} | {r['first_trace_s']:.4f} | {r['prepare_s']:.4f} | "
            f"{ratio:.1f} | {r['same']} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Measure, print and write the report (``--out``, and ``--out`` + ``.csv``)."""
    from ...datasets.atomic import write_text_atomic

    ap = argparse.ArgumentParser(prog="python -m dispbench.harness.tools.edit",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, help="markdown file to write (default: print only)")
    ap.add_argument("--full", action="store_true", help="the paper suite's cases")
    ap.add_argument("--threads", type=int, default=2, help="threads per method (default 2)")
    ap.add_argument("--no-verify", action="store_true",
                    help="skip the bitwise comparison with the fresh build's hits")
    args = ap.parse_args(argv)
    if args.threads < 1:
        raise SystemExit(f"--threads: must be >= 1, got {args.threads}")
    cases = FULL if args.full else SMALL
    rows = measure(cases, args.threads, verify=not args.no_verify,
                   log=lambda s: print(s, file=sys.stderr))
    text = report(rows, args.threads, args.full)
    print(text)
    if args.out is not None:
        write_text_atomic(args.out, text)
        csv_path = args.out.with_suffix(".csv")
        with open(csv_path, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=FIELDS)
            w.writeheader()
            w.writerows(rows)
        print(f"wrote {args.out} and {csv_path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
