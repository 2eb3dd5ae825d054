"""The benchmark driver end to end: suites, isolated runs, failures as rows, resume after a
kill, rerun skipping, metrics recomputed from raw outputs, and a Dask executor.

Tiny ray counts throughout; timings are produced, never asserted."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dispbench.harness import cli, metrics, references, results
from dispbench.harness.runner import Options, Selection, run_suite
from dispbench.harness.suite import load_suite
from dispbench.harness.worker import import_plugins
from dispbench.methods import registry

# Test-only methods, registered at run time by a plugin file that every worker imports.
PLUGIN = '''
import os, time
import numpy as np
from dispbench.methods import BuildStats, Hits, Method, register


class _Base(Method):
    knob = "N"
    description = "test-only"
    params = {"N": "level", "threads": "threads"}

    def __init__(self, N=1, threads=0, **unknown):
        super().__init__(threads=threads, **unknown)
        self.N = N

    def prepare(self, scene):
        self.scene = scene
        return BuildStats(0.0, 0, 0)

    def _trace(self, rays):
        n = len(rays)
        return Hits(np.full(n, np.inf), np.full(n, -1, np.int32), np.zeros((n, 2)),
                    np.zeros((n, 3)), counters={"steps": np.ones(n, np.int32)})

    def memory_bytes(self):
        return 0


@register
class Misses(_Base):
    name = "t_misses"


@register
class Boom(_Base):
    name = "t_boom"

    def prepare(self, scene):
        raise RuntimeError("boom in prepare")


@register
class Exits(_Base):
    name = "t_exit"

    def _trace(self, rays):
        os._exit(7)


@register
class Hog(_Base):
    name = "t_hog"

    def prepare(self, scene):
        raise MemoryError("would need 1.5 TB, 20 GB available")


@register
class Grabs(_Base):
    name = "t_grab"

    def prepare(self, scene):
        self.buf = np.ones(2**31)  # 16 GB: beyond the worker's address-space cap
        return super().prepare(scene)


@register
class Sleeps(_Base):
    name = "t_sleep"

    def prepare(self, scene):
        time.sleep(self.N / 10)  # N tenths of a second
        return super().prepare(scene)
'''
TEST_METHODS = ("t_misses", "t_boom", "t_exit", "t_hog", "t_grab", "t_sleep")


@pytest.fixture
def plugin(tmp_path):
    """The plugin file, imported here too; its methods are unregistered afterwards."""
    p = tmp_path / "driver_plugin.py"
    p.write_text(PLUGIN)
    import_plugins([str(p)])
    yield str(p)
    for name in TEST_METHODS:
        registry.unregister(name)


def _suite(tmp_path, body: str, name: str = "t") -> str:
    p = tmp_path / f"{name}.toml"
    p.write_text('[defaults]\nrepeats = 1\nwarmup = 0\ntime_limit_s = 30\n'
                 '[defaults.rays]\nprimary = { width = 8, height = 8 }\n' + body)
    return str(p)


def _available_raysets(names):
    out = []
    for n in names:
        try:
            references.ray_generator(n)
            out.append(n)
        except ValueError:
            pass
    return out


def _opts(tmp_path, **kw) -> Options:
    return Options(results_dir=tmp_path / "res", cache_dir=tmp_path / "cache", progress=False,
                   **kw)


def test_builtin_suites_parse_and_default_covers_the_brief():
    for name in ("quick", "default", "paper"):
        assert load_suite(name).jobs
    d = load_suite("default").jobs
    assert {j.method.name for j in d} >= {"direct", "pretess", "march"}
    assert {j.scene.name for j in d} >= {"icosphere", "bumpy"}
    assert {j.knob_value for j in d} >= {1, 4, 16, 64, 100, 256}
    assert {j.rayset.name for j in d} >= {"primary", "shadow", "random"}
    assert {j.threads for j in d} == {1, 2}
    assert len({j.run_key for j in d}) == len(d)
    paper = load_suite("paper").jobs
    assert any(j.scene.name == "pottery" and j.knob_value == 80 for j in paper)
    assert any(j.scene.name == "terrain" and j.knob_value == "per-face" for j in paper)


def test_bad_suite_names_the_field(tmp_path):
    with pytest.raises(ValueError, match="unknown key"):
        load_suite(_suite(tmp_path, '[[sweep]]\nmethods = ["direct"]\nN = [1]\n'
                          'scenes = ["icosphere"]\nraysets = ["primary"]\nthreads = [1]\n'
                          'bogus = 1\n'))
    with pytest.raises(ValueError, match="threads"):
        load_suite(_suite(tmp_path, '[[sweep]]\nmethods = ["direct"]\nN = [1]\n'
                          'scenes = ["icosphere"]\nraysets = ["primary"]\nthreads = [0]\n'))
    with pytest.raises(ValueError, match="unknown suite"):
        load_suite("no-such-suite")


@pytest.mark.slow  # 6-60 s of worker processes: CI's make test-slow runs it
def test_quick_suite_end_to_end(tmp_path, capsys):
    methods = [m for m in ("direct", "pretess", "march") if m in registry.names()]
    raysets = _available_raysets(["primary", "shadow", "random", "inside"])
    args = ["bench", "--suite", "quick", "--results", str(tmp_path / "res"), "--cache",
            str(tmp_path / "cache"), "--no-progress"]
    for m in methods:
        args += ["--method", m]
    for r in raysets:
        args += ["--rayset", r]
    t0 = time.perf_counter()
    assert cli.main(args) == 0
    elapsed = time.perf_counter() - t0
    out = capsys.readouterr().out
    assert "Mrays/s" in out and "0 not ok" in out, out

    sel = Selection(methods, (), raysets)
    jobs = [j for j in load_suite("quick").jobs if sel.keep(j)]
    csv_path = tmp_path / "res" / "runs.csv"
    rows = results.read_rows(csv_path)
    assert len(rows) == len(jobs) and {r["run_key"] for r in rows} == {j.run_key for j in jobs}
    header = next(iter(rows)).keys()
    assert set(results.COLUMNS) <= set(header)
    assert list(header) == results.columns_for(rows)
    for r in rows:
        assert r["status"] == "ok", r["reason"]
        assert 0 <= float(r["hit_agreement"]) <= 1
        assert int(r["n_rays"]) > 0 and float(r["trace_s_min"]) <= float(r["trace_s_median"])
        assert int(r["peak_rss_bytes"]) > 0 and int(r["memory_bytes"]) >= 0
        assert r["git_sha"] and r["host"] and r["cpu"] and r["date"]
        assert f"OMP_NUM_THREADS={r['threads']}" in r["thread_env"]
        assert r["reference"].startswith("analytic sphere")
    # The icosphere's micro-surface converges to its sphere: error falls as N grows.
    err = {int(r["knob_value"]): float(r["t_err_p99"]) for r in rows
           if r["method"] == "direct" and r["rayset"] == "primary" and r["threads"] == "1"}
    assert err[1] > err[4] > err[16]
    for name in ("speed", "build", "memory", "accuracy", "crossover", "agreement"):
        assert (tmp_path / "res" / "tables" / f"{name}.md").read_text().startswith("# ")
    assert "machine:" in (tmp_path / "res" / "README.md").read_text()

    # Metrics are recomputable from the raw per-ray outputs, with no re-trace.
    for r in rows:
        with np.load(tmp_path / "res" / "raw" / f"{r['run_key']}.npz") as z:
            meta = json.loads(str(z["meta"]))
            assert not Path(meta["reference_path"]).is_absolute()  # valid in any checkout
            ref = references.load(results.reference_of_raw(meta, tmp_path / "cache"))
            m = metrics.accuracy(z["t"], z["normal"], ref.t, ref.normal, ref.rays.directions,
                                 meta["scene_size"])
        for k in ("hit_agreement", "false_misses", "t_err_p99", "normal_err_p99_deg"):
            # The CSV keeps 4 significant digits.
            assert float(r[k]) == pytest.approx(m[k], rel=1e-3, abs=1e-12), k
    print(f"quick suite: {len(rows)} runs in {elapsed:.1f} s")
    # ... and the CLI does it for the whole table, leaving it unchanged.
    assert cli.main(["bench", "--recompute-metrics", "--results", str(tmp_path / "res"),
                     "--cache", str(tmp_path / "cache")]) == 0
    n_ok = sum(r["status"] == "ok" for r in rows)
    assert f"rescored {n_ok} row(s)" in capsys.readouterr().out
    assert results.read_rows(csv_path) == rows
    # Without the cache the rows stay as they were, and the CLI says how many and why.
    assert cli.main(["bench", "--recompute-metrics", "--results", str(tmp_path / "res"),
                     "--cache", str(tmp_path / "nowhere")]) == 0
    assert f"not rescored: {n_ok} ok row(s), reference missing" in capsys.readouterr().err
    assert results.read_rows(csv_path) == rows

    # A rerun skips every finished row; --force reruns the selected ones.
    suite = load_suite("quick")
    assert run_suite(suite, _opts(tmp_path), sel) == []
    one = Selection(methods[:1], (), ["primary"], (1,), ("1",))
    again = run_suite(suite, _opts(tmp_path, force=True), one)
    assert len(again) == 1 and again[0]["status"] == "ok"
    assert len(results.read_rows(csv_path)) == len(jobs)


@pytest.mark.slow  # 6-60 s of worker processes: CI's make test-slow runs it
def test_failures_become_rows_with_reasons(tmp_path, plugin):
    body = ('[[sweep]]\nmethods = ["t_misses", "t_boom", "t_exit", "t_hog"]\nN = [1]\n'
            'scenes = ["icosphere"]\nraysets = ["primary"]\nthreads = [1]\n'
            '[[sweep]]\nmethods = ["t_sleep"]\nN = [600]\ntime_limit_s = 3\n'
            'scenes = ["icosphere"]\nraysets = ["primary"]\nthreads = [1]\n'
            '[[sweep]]\nmethods = ["t_grab"]\nN = [1]\nmemory_limit_gb = 2\n'
            'scenes = ["icosphere"]\nraysets = ["primary"]\nthreads = [1]\n')
    run_suite(load_suite(_suite(tmp_path, body)), _opts(tmp_path, plugins=[plugin]))
    rows = {r["method"]: r for r in results.read_rows(tmp_path / "res" / "runs.csv")}
    assert rows["t_misses"]["status"] == "ok"
    assert float(rows["t_misses"]["false_misses"]) > 0  # the sphere is in view
    assert float(rows["t_misses"]["mean_steps"]) == 1.0
    assert rows["t_boom"]["status"] == "error"
    assert "RuntimeError: boom in prepare" in rows["t_boom"]["reason"]
    assert rows["t_exit"]["status"] == "crashed" and "status 7" in rows["t_exit"]["reason"]
    assert rows["t_hog"]["status"] == "out of memory"
    assert "1.5 TB" in rows["t_hog"]["reason"]
    assert rows["t_sleep"]["status"] == "timeout" and "3 s" in rows["t_sleep"]["reason"]
    # A real allocation beyond the worker's address-space cap.
    assert rows["t_grab"]["status"] == "out of memory", rows["t_grab"]["reason"]
    # Errors and crashes are retried on the next run; finished statuses are not.
    again = run_suite(load_suite(_suite(tmp_path, body)), _opts(tmp_path, plugins=[plugin]))
    assert sorted(r["method"] for r in again) == ["t_boom", "t_exit"]


@pytest.mark.slow  # 6-60 s of worker processes: CI's make test-slow runs it
def test_killed_sweep_leaves_a_valid_table_and_resumes(tmp_path, plugin):
    body = ('[[sweep]]\nmethods = ["t_sleep"]\nN = [3, 4, 5, 6, 7]\n'
            'scenes = ["icosphere"]\nraysets = ["primary"]\nthreads = [1]\n')
    suite_file = _suite(tmp_path, body)
    csv_path = tmp_path / "res" / "runs.csv"
    cmd = [sys.executable, "-m", "dispbench.harness.cli", "bench", "--suite", suite_file,
           "--results", str(tmp_path / "res"), "--cache", str(tmp_path / "cache"),
           "--plugin", plugin, "--no-progress"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not results.read_rows(csv_path) and time.monotonic() < deadline:
            assert proc.poll() is None, "the bench ended before it could be killed"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the bench and its worker
        proc.wait()
    before = results.read_rows(csv_path)
    assert 1 <= len(before) < 5
    assert all(r["status"] == "ok" and r["run_key"] for r in before)
    written = run_suite(load_suite(suite_file), _opts(tmp_path, plugins=[plugin]))
    after = results.read_rows(csv_path)
    assert len(written) == 5 - len(before)
    assert len(after) == 5 and all(r["status"] == "ok" for r in after)
    assert {r["run_key"] for r in before} <= {r["run_key"] for r in after}


@pytest.mark.slow  # 6-60 s of worker processes: CI's make test-slow runs it
def test_dask_executor_on_a_local_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    body = ('[[sweep]]\nmethods = ["direct"]\nN = [1, 2]\nscenes = ["icosphere"]\n'
            'raysets = ["primary"]\nthreads = [1]\n')
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        written = run_suite(load_suite(_suite(tmp_path, body)),
                            _opts(tmp_path, executor="dask", scheduler=cluster.scheduler_address))
    assert len(written) == 2
    for r in results.read_rows(tmp_path / "res" / "runs.csv"):
        assert r["status"] == "ok", r["reason"]
        assert r["host"] == socket.gethostname()


def test_rows_of_an_edited_suite_are_pruned(tmp_path):
    from dispbench.harness.runner import prune_stale

    body = ('[[sweep]]\nmethods = ["direct"]\nN = [1]\nscenes = ["icosphere"]\n'
            'raysets = ["primary"]\nthreads = [1]\n')
    suite = load_suite(_suite(tmp_path, body))
    csv_path = tmp_path / "res" / "runs.csv"
    (tmp_path / "res" / "raw").mkdir(parents=True)
    stale = tmp_path / "res" / "raw" / "stale.npz"
    stale.write_bytes(b"")
    keep = suite.jobs[0].run_key
    for key, name in [(keep, "t"), ("stale", "t"), ("other", "another-suite")]:
        results.upsert(csv_path, {"run_key": key, "suite": name, "status": "ok"})
    assert prune_stale(tmp_path / "res", suite) == 1
    assert {r["run_key"] for r in results.read_rows(csv_path)} == {keep, "other"}
    assert not stale.exists()
