"""One benchmark configuration in a fresh process: ``python -m dispbench.harness.worker JOB OUT``.

JOB is a JSON file written by the runner; OUT receives one JSON object (the row's measured
fields), written atomically. Kinds: ``reference`` (generate and cache a ray set and its
reference answer) and ``run`` (prepare, warm up, time repeats, store the raw per-ray outputs,
score them). A Python error becomes a row with status ``error`` (``out of memory`` for a
MemoryError, ``unavailable`` for a method whose optional library is missing) and the reason;
a crash or a kill leaves no OUT and the runner writes the row.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

# Thread-count variables of the libraries a method may pull in, pinned by the runner.
THREAD_ENV_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                   "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "BLIS_NUM_THREADS",
                   "TBB_NUM_THREADS", "NUMBA_NUM_THREADS")


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(r if sys.platform == "darwin" else r * 1024)


def machine() -> dict[str, Any]:
    """Where the worker runs: host, CPU, cores, Python, the thread variables, and the full
    ``environment`` record (JSON: versions, compiler flags, OS, RAM, CPU flags)."""
    from .environment import environment
    from .environment import machine as identity

    return {**identity(),
            "thread_env": ";".join(f"{v}={os.environ[v]}" for v in THREAD_ENV_VARS
                                   if v in os.environ),
            "environment": json.dumps(environment(), sort_keys=True)}


def import_plugins(plugins: list[str]) -> None:
    """Import modules (dotted names or .py paths) that register extra methods, each once per
    process (methods/registry.py, ``load_plugins``)."""
    from ..methods.registry import load_plugins

    load_plugins(plugins)


def _die_with_parent() -> None:
    # Linux: SIGKILL this worker when the runner dies, so a killed sweep leaves no orphans.
    try:
        import ctypes
        import signal

        ctypes.CDLL(None).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort on platforms without prctl
        pass


def write_json_atomic(path: Path, obj: dict[str, Any]) -> None:
    """Write JSON via a temporary file and os.replace (never a half-written file)."""
    from ..datasets.atomic import write_text_atomic

    write_text_atomic(path, json.dumps(obj, default=_jsonable))


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _scene(job: dict[str, Any]):
    from ..datasets import make_scene

    return make_scene(job["scene"]["name"], **job["scene"]["params"])


def save_raw(path: Path, hits, trace_s: list[float], meta: dict[str, Any]) -> None:
    """Store a run's per-ray outputs (npz, atomically) for later metrics."""
    from .results import save_npz_atomic

    arrays = {"t": hits.t, "prim": hits.prim, "bary": hits.bary, "normal": hits.normal,
              "trace_s": np.asarray(trace_s)}
    arrays.update({f"counter_{k}": np.asarray(v) for k, v in hits.counters.items()})
    save_npz_atomic(path, **arrays, meta=np.asarray(json.dumps(meta, default=_jsonable)))


def run_reference(job: dict[str, Any]) -> dict[str, Any]:
    """Generate and cache the ray set and its reference answer."""
    from . import references
    from .suite import Named

    scene = _scene(job)
    t0 = time.perf_counter()
    ref = references.ensure(scene, Named(job["rayset"]["name"], job["rayset"]["params"]),
                            job["reference"], Path(job["cache"]), threads=0)
    return {"status": "ok", "n_rays": len(ref.rays), "reference": ref.description,
            "scene_key": scene.key,
            "wall_s": time.perf_counter() - t0}


def run_config(job: dict[str, Any]) -> dict[str, Any]:
    """Prepare, warm up and time one configuration; store raw outputs and score them."""
    from ..methods import create
    from . import metrics, references
    from .suite import Named

    out: dict[str, Any] = {}
    scene = _scene(job)
    out["scene_key"] = scene.key
    rs = Named(job["rayset"]["name"], job["rayset"]["params"])
    path = references.reference_path(Path(job["cache"]), scene, rs, job["reference"])
    if not path.exists():
        raise RuntimeError(f"reference missing: {path} (the runner prepares it first)")
    ref = references.load(path)
    rays = ref.rays
    out.update(n_rays=len(rays), reference=ref.description)
    # The knob value goes to the method as the suite gave it ("per-face" included): a level
    # method resolves it for this scene at prepare (methods/level.py, resolve_level).
    m = create(job["method"], **job["params"])
    out["rss_before_prepare_bytes"] = peak_rss_bytes()

    t0 = time.perf_counter()
    stats = m.prepare(scene)
    out["build_s"] = time.perf_counter() - t0
    out["memory_bytes"] = int(m.memory_bytes())
    out["micro_triangles"] = int(stats.micro_triangles)

    for _ in range(int(job["warmup"])):
        m.trace(rays)
    times, refine = [], []
    hits = None
    for _ in range(max(1, int(job["repeats"]))):
        t0 = time.perf_counter()
        hits = m.trace(rays)
        # An optional precision step the method times itself (stats["refine_s"]) is recorded
        # apart, not as trace time (docs/timing.md).
        refine.append(float(hits.stats.get("refine_s", 0.0)))
        times.append(time.perf_counter() - t0 - refine[-1])
    assert hits is not None
    out["peak_rss_bytes"] = peak_rss_bytes()
    # A lazily building method (cache) holds more once it has traced: keep the larger.
    out["memory_bytes"] = max(out["memory_bytes"], int(m.memory_bytes()))
    med = statistics.median(times)
    out.update(trace_s_median=med, trace_s_min=min(times), trace_s_max=max(times),
               repeats=len(times),
               warmup=int(job["warmup"]),
               mrays_per_s=len(rays) / med / 1e6 if med > 0 else float("nan"),
               refine_s=statistics.median(refine))

    out.update(metrics.accuracy(hits.t, hits.normal, ref.t, ref.normal, rays.directions,
                                scene.size))
    out.update(metrics.counter_means(hits.counters))
    out["stats"] = json.dumps(dict(sorted(hits.stats.items())), separators=(",", ":"))
    save_raw(Path(job["raw_path"]), hits, times, {
        "run_key": job["run_key"], "scene_key": scene.key, "scene_size": scene.size,
        # Relative to the cache folder, so that the raw file is valid in any checkout.
        "reference_path": str(path.relative_to(Path(job["cache"]))),
        "method": job["method"], "params": job["params"],
    })
    out["status"] = "ok"
    out["reason"] = ""
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the job in ``argv[0]`` and write its result to ``argv[1]``."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m dispbench.harness.worker JOB.json OUT.json", file=sys.stderr)
        return 2
    _die_with_parent()
    job = json.loads(Path(argv[0]).read_text())
    limit_gb = float(job.get("memory_limit_gb") or 0)
    if limit_gb > 0:
        cap = int(limit_gb * 1e9)
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    t_start = time.perf_counter()
    result: dict[str, Any] = machine()
    from ..methods.registry import MethodUnavailableError

    try:
        import_plugins(job.get("plugins", []))
        fn = run_reference if job["kind"] == "reference" else run_config
        result.update(fn(job))
    except MethodUnavailableError as e:
        # An optional library missing on this machine (the reason says how to install it).
        result.update(status="unavailable", reason=_one_line(e))
    except MemoryError as e:
        result.update(status="out of memory", reason=_one_line(e) or "MemoryError",
                      peak_rss_bytes=peak_rss_bytes())
    except Exception as e:  # noqa: BLE001 - every failure becomes a row with its reason
        traceback.print_exc()
        result.update(status="error", reason=f"{type(e).__name__}: {_one_line(e)}",
                      peak_rss_bytes=peak_rss_bytes())
    result.setdefault("wall_s", time.perf_counter() - t_start)
    write_json_atomic(Path(argv[1]), result)
    return 0


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())[:300]


if __name__ == "__main__":
    sys.exit(main())
