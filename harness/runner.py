"""The sweep runner: every configuration in a fresh worker process, rows written as runs end.

``run_suite`` expands a suite, skips finished runs (unless forced), prepares each ray set and
its reference once, then runs each configuration through an executor: ``local`` (one at a
time on this machine, the default, for timing fidelity) or ``dask`` (an existing Dask
distributed cluster; each row records the host that ran it). Every run is
``python -m dispbench.harness.worker`` in a fresh process with pinned thread variables and a
time limit; a crash, a timeout or running out of memory becomes a row with its reason.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from . import results
from .suite import Job, Suite, canonical

WORKER_MODULE = f"{__package__}.worker"


@dataclass
class Options:
    """Where results and caches go and how runs are executed."""

    results_dir: Path = Path("results")
    cache_dir: Path = Path(".cache")
    force: bool = False
    plugins: list[str] = field(default_factory=list)
    executor: str = "local"
    scheduler: str | None = None
    progress: bool = True
    time_limit_s: float | None = None
    repeats: int | None = None
    tables: bool = True

    def __post_init__(self) -> None:
        from ..datasets.validation import check_int, check_number

        if self.time_limit_s is not None:
            check_number("time_limit_s", self.time_limit_s, positive=True)
        if self.repeats is not None:
            check_int("repeats", self.repeats, 1, 10**6)


@dataclass
class Selection:
    """Command-line filters: empty means everything."""

    methods: Sequence[str] = ()
    scenes: Sequence[str] = ()
    raysets: Sequence[str] = ()
    threads: Sequence[int] = ()
    levels: Sequence[str] = ()

    def keep(self, j: Job) -> bool:
        """Whether job ``j`` passes every filter."""
        return ((not self.methods or j.method.name in self.methods)
                and (not self.scenes or j.scene.name in self.scenes)
                and (not self.raysets or j.rayset.name in self.raysets)
                and (not self.threads or j.threads in self.threads)
                and (not self.levels or str(j.knob_value) in self.levels))


# -- environment -------------------------------------------------------------------------------

def git_state() -> tuple[str, str]:
    """(short sha, "true"/"false" dirty) of the checkout holding this code, ignoring results/."""
    root = Path(__file__).resolve().parents[1]

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
    try:
        sha = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".",
                    ":(exclude)results")
        return sha, "true" if dirty else "false"
    except (OSError, subprocess.SubprocessError):
        return "unknown", ""


def code_label() -> str:
    """The commit a tool's report was measured on, for its header: "commit <sha>" and, when
    the checkout has uncommitted changes outside results/, a warning that it is not that
    commit's code."""
    sha, dirty = git_state()
    return f"commit {sha}" + (" with uncommitted changes" if dirty == "true" else "")


def pinned_env(threads: int) -> dict[str, str]:
    """This environment with every library thread-count variable set to ``threads``."""
    from .worker import THREAD_ENV_VARS

    env = dict(os.environ)
    for v in THREAD_ENV_VARS:
        env[v] = str(threads)
    env["PYTHONHASHSEED"] = "0"
    return env


# -- one job in a fresh process ------------------------------------------------------------------

def execute(job: dict[str, Any]) -> dict[str, Any]:
    """Run one job dict in a fresh worker process; always returns a result dict.

    Module-level so that a Dask worker can run it: the subprocess then starts on that host.
    """
    from .worker import THREAD_ENV_VARS, machine

    limit = float(job["time_limit_s"])
    env = pinned_env(int(job["threads"]))
    base = machine()
    base["thread_env"] = ";".join(f"{v}={env[v]}" for v in THREAD_ENV_VARS)
    with tempfile.TemporaryDirectory(prefix="dispbench-job-") as tmp:
        jp, op = Path(tmp, "job.json"), Path(tmp, "out.json")
        jp.write_text(json.dumps(job))
        with open(Path(tmp, "stderr"), "w+") as err:
            t0 = time.perf_counter()
            proc = subprocess.Popen([sys.executable, "-m", WORKER_MODULE, str(jp), str(op)],
                                    env=env, stdout=subprocess.DEVNULL, stderr=err)
            try:
                proc.wait(timeout=limit)
                timed_out = False
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                timed_out = True
            except BaseException:
                proc.kill()  # Ctrl-C or an executor shutdown: never leave the worker running
                proc.wait()
                raise
            wall = time.perf_counter() - t0
            err.seek(0)
            tail = [ln for ln in err.read().splitlines() if ln.strip()][-1:]
        if timed_out:
            return {**base, "status": "timeout", "wall_s": wall,
                    "reason": f"exceeded the time limit of {limit:g} s"}
        if op.exists():
            out = json.loads(op.read_text())
            return {**base, **out}
        rc = proc.returncode
        if rc < 0:
            name = signal.Signals(-rc).name
            why = f"killed by {name}"
            if -rc == signal.SIGKILL:
                why += " (possibly the kernel's out-of-memory killer)"
        else:
            why = f"worker exited with status {rc} without a result"
        if tail:
            why += f"; stderr: {tail[0][:200]}"
        return {**base, "status": "crashed", "reason": why, "wall_s": wall}


# -- executors ---------------------------------------------------------------------------------

Executor = Callable[[list[dict[str, Any]]], Iterable[tuple[int, dict[str, Any]]]]


def local_executor(jobs: list[dict[str, Any]]) -> Iterable[tuple[int, dict[str, Any]]]:
    """One job at a time on this machine, in order."""
    for i, j in enumerate(jobs):
        yield i, execute(j)


def dask_executor(address: str) -> Executor:
    """Send jobs to the Dask distributed scheduler at ``address`` (``pip install
    dispbench[dask]``); results come back as they finish."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ValueError("--executor dask needs the optional extra: "
                         "pip install 'dispbench[dask]'") from None

    def run(jobs: list[dict[str, Any]]) -> Iterable[tuple[int, dict[str, Any]]]:
        with Client(address, timeout="30s") as client:
            futs = {client.submit(execute, j, pure=False): i for i, j in enumerate(jobs)}
            for fut in as_completed(futs):
                i = futs[fut]
                try:
                    yield i, fut.result()
                except Exception as e:  # noqa: BLE001 - a lost worker is a crashed run
                    yield i, {"status": "crashed",
                              "reason": f"dask: {type(e).__name__}: {' '.join(str(e).split())}"}
    return run


def make_executor(opts: Options) -> Executor:
    """The executor named in ``opts``."""
    if opts.executor == "local":
        return local_executor
    if opts.executor == "dask":
        if not opts.scheduler:
            raise ValueError("--executor dask needs --scheduler ADDRESS")
        return dask_executor(opts.scheduler)
    raise ValueError(f"executor: unknown {opts.executor!r}; known: local, dask")


# -- the sweep ---------------------------------------------------------------------------------

def job_dict(j: Job, opts: Options, kind: str = "run", raw_path: Path | None = None
             ) -> dict[str, Any]:
    """The JSON a worker receives (raw outputs to ``raw_path``, by default
    ``RESULTS/raw/<run_key>.npz``)."""
    limit = opts.time_limit_s if opts.time_limit_s is not None else j.time_limit_s
    if kind == "reference":
        limit = max(limit, float(j.reference.get("time_limit_s", limit)))
    return {
        "kind": kind, "run_key": j.run_key, "method": j.method.name, "knob": j.knob,
        "params": j.params, "threads": j.threads if kind == "run" else (os.cpu_count() or 1),
        "scene": {"name": j.scene.name, "params": j.scene.params},
        "rayset": {"name": j.rayset.name, "params": j.rayset.params},
        "reference": j.reference, "repeats": opts.repeats or j.repeats, "warmup": j.warmup,
        "time_limit_s": limit, "memory_limit_gb": j.memory_limit_gb,
        "cache": str(Path(opts.cache_dir).resolve()),
        "raw_path": str((raw_path or Path(opts.results_dir) / "raw" / f"{j.run_key}.npz"
                         ).resolve()),
        "plugins": [str(Path(p).resolve()) if p.endswith(".py") else p for p in opts.plugins],
    }


def identity(j: Job) -> dict[str, Any]:
    """The identity columns a job fixes before it runs."""
    return {
        "run_key": j.run_key, "method": j.method.name, "knob": j.knob,
        "knob_value": j.knob_value, **results.level_columns(j.knob_value),
        "params": canonical(j.params), "scene": j.scene.name,
        "scene_params": j.scene.json(), "rayset": j.rayset.name,
        "rayset_params": j.rayset.json(), "threads": j.threads,
    }


def _ref_group(j: Job) -> str:
    return canonical([j.scene.name, j.scene.params, j.rayset.name, j.rayset.params,
                      j.reference])


def prune_stale(results_dir: Path, suite: Suite, key: tuple[str, ...] | None = None) -> int:
    """Drop rows (and raw files) last written by ``suite`` in result set ``key`` (all sets
    when None) whose configuration the suite no longer contains (its file was edited);
    returns how many were dropped. Rows of other machines and commits are kept."""
    csv_path = Path(results_dir) / "runs.csv"
    keys = {j.run_key for j in suite.jobs}
    rows = results.read_rows(csv_path)

    def stale(r: dict[str, str]) -> bool:
        return (r.get("suite") == suite.name and r["run_key"] not in keys
                and (key is None or results.set_key(r) == key))
    keep = [r for r in rows if not stale(r)]
    if len(keep) == len(rows):
        return 0
    live = {r["run_key"] for r in keep}
    for r in rows:
        if stale(r) and r["run_key"] not in live:
            (Path(results_dir) / "raw" / f"{r['run_key']}.npz").unlink(missing_ok=True)
    results.write_rows(csv_path, keep)
    return len(rows) - len(keep)


def current_set() -> tuple[dict[str, Any], tuple[str, ...]]:
    """The environment columns every row of a run on this machine and checkout carries
    (host, cpu, cores, python, git_sha, git_dirty), and the result set they name."""
    from .environment import machine

    sha, dirty = git_state()
    cols = {**machine(), "git_sha": sha, "git_dirty": dirty}
    return cols, results.set_key(cols)


def run_suite(suite: Suite, opts: Options, selection: Selection | None = None
              ) -> list[dict[str, Any]]:
    """Run the selected, unfinished jobs of ``suite``; returns the rows written."""
    from .worker import import_plugins

    import_plugins(opts.plugins)
    selection = selection or Selection()
    jobs = [j for j in suite.jobs if selection.keep(j)]
    csv_path = Path(opts.results_dir) / "runs.csv"
    here, key = current_set()
    prune_stale(Path(opts.results_dir), suite, key)
    # A folder's primary set (the one its tables show) is pinned by its first run here: this
    # set in a new folder, else the one its tables already showed. A later run on another
    # machine or commit is reported apart and never replaces it (docs/results.md).
    if results.read_primary(opts.results_dir) is None:
        before = results.primary_key(results.read_rows(csv_path))
        results.write_primary(opts.results_dir, before or key)
    # Only rows measured by this machine and commit count as finished: a fresh clone (or new
    # code) measures again instead of trusting the committed numbers of another revision,
    # and its rows sit beside the committed ones instead of replacing them.
    # (Dask rows carry the host that ran them, so there a finished row is one of this commit.)
    done = set() if opts.force else results.finished_keys(
        csv_path, key if opts.executor == "local" else here["git_sha"])
    todo = [j for j in jobs if j.run_key not in done]
    executor = make_executor(opts)
    env_cols = {"git_sha": here["git_sha"], "git_dirty": here["git_dirty"],
                "suite": suite.name, "suite_path": "" if suite.builtin else suite.path}

    groups: dict[str, Job] = {}
    for j in todo:
        groups.setdefault(_ref_group(j), j)
    written: list[dict[str, Any]] = []
    from .labels import clip

    bar = tqdm(total=len(groups) + len(todo), desc=f"bench {clip(suite.name)}", unit="run",
               disable=not opts.progress, dynamic_ncols=True, file=sys.stderr)
    try:
        # 1. Ray sets and references, once per (scene, ray set).
        ref_fail: dict[str, str] = {}
        ref_jobs = [job_dict(j, opts, "reference") for j in groups.values()]
        keys = list(groups)
        bar.set_postfix_str(f"references for {len(keys)} ray set(s)")
        for i, res in executor(ref_jobs):
            if res.get("status") != "ok":
                ref_fail[keys[i]] = f"reference: {res.get('status')}: {res.get('reason', '')}"
            bar.update(1)

        # 2. The runs; a failed reference fails its runs without launching them.
        runnable = [j for j in todo if _ref_group(j) not in ref_fail]
        for j in todo:
            if _ref_group(j) in ref_fail:
                row = {**here, **identity(j), **env_cols, "status": "error",
                       "reason": ref_fail[_ref_group(j)], "date": _now()}
                results.upsert(csv_path, row)
                written.append(row)
                bar.update(1)
        if runnable:
            bar.set_postfix_str(runnable[0].label())
        primary = results.primary_key(results.read_rows(csv_path), opts.results_dir) or key
        run_dicts = [job_dict(j, opts, raw_path=results.raw_file(opts.results_dir, j.run_key,
                                                                  key, primary))
                     for j in runnable]
        for i, res in executor(run_dicts):
            j = runnable[i]
            res.pop("rayset_source", None)
            row = {**res, **identity(j), **env_cols, "date": _now()}
            results.upsert(csv_path, row)
            written.append(row)
            bar.update(1)
            if opts.executor == "local" and i + 1 < len(runnable):
                bar.set_postfix_str(runnable[i + 1].label())
            else:
                bar.set_postfix_str(f"done {j.label()}: {row.get('status')}")
    finally:
        bar.close()
        if opts.tables and csv_path.exists():
            from .tables import write_all

            write_all(Path(opts.results_dir), Path(opts.cache_dir))
    return written


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def recompute_metrics(results_dir: Path, cache_dir: Path = Path(".cache")
                      ) -> tuple[int, dict[str, int]]:
    """Rescore every ok row from its raw per-ray outputs and cached reference (no re-trace);
    returns the number of rows updated and, by reason, the ok rows that could not be. A raw
    or reference file that cannot be read (truncated, corrupt, modified) leaves its row as it
    was and is reported with a warning."""
    import warnings

    import numpy as np

    from . import metrics, references

    csv_path = Path(results_dir) / "runs.csv"
    rows = results.read_rows(csv_path)
    primary = results.primary_key(rows, results_dir)
    n = 0
    skipped: dict[str, int] = {}

    def skip(reason: str) -> None:
        skipped[reason] = skipped.get(reason, 0) + 1

    for r in rows:
        raw = results.raw_file(results_dir, r["run_key"], results.set_key(r), primary)
        if r.get("status") != "ok":
            continue
        if not raw.exists():
            skip("raw output missing")
            continue
        try:
            with np.load(raw, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            meta = json.loads(str(arrays["meta"]))
            ref_path = results.reference_of_raw(meta, cache_dir)
            if not ref_path.exists():
                skip("reference missing")
                continue
            ref = references.load(ref_path)
            acc = metrics.accuracy(arrays["t"], arrays["normal"], ref.t, ref.normal,
                                   ref.rays.directions, float(meta["scene_size"]))
            counters = metrics.counter_means({k[8:]: v for k, v in arrays.items()
                                              if k.startswith("counter_")})
        except Exception as e:  # noqa: BLE001 - BadZipFile, EOFError, KeyError, ValueError...
            skip("unreadable raw or reference file")
            msg = f"{raw}: {type(e).__name__}: {' '.join(str(e).split())[:200]}"
            warnings.warn(f"recompute-metrics: skipped {msg}", RuntimeWarning, stacklevel=2)
            continue
        r.update(acc)
        r.update(counters)
        n += 1
    results.write_rows(csv_path, rows)
    return n, skipped
