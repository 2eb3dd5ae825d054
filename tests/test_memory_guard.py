"""The one memory guard (methods/memory.py) of the methods that allocate with N^2 or a node
budget, and the interruptible builds: estimates come from the kernels' own plans, refusals
name both numbers before anything is allocated, and Ctrl-C stops a long build."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import dispbench as db
from dispbench.methods import memory
from dispbench.methods.hierstore.method import HierStoreMemoryError
from dispbench.methods.memory import InsufficientMemoryError, guard

from conftest import shared_scene


def test_guard_names_both_numbers_and_the_hint():
    assert guard(100, "x at N = 4", "lower N", available=100) == 100
    with pytest.raises(InsufficientMemoryError) as e:
        guard(101, "x at N = 4", "lower N", available=100)
    msg = str(e.value)
    assert "x at N = 4 needs an estimated" in msg and "(101 bytes)" in msg
    assert "(100 bytes) is available; lower N" in msg
    assert isinstance(e.value, MemoryError) and (e.value.need, e.value.available) == (101, 100)
    assert memory.available_bytes() > 0


def test_hier_at_the_largest_level_refuses_at_once():
    """Issue 21's hang: hier at N = 32767 on the icosahedron grew at 0.5 GB/s for minutes.
    Its estimate (quadtree and build, about 33 GiB with two threads) is refused before any
    allocation, on this machine or on one made to look just too small."""
    ico = db.scene("icosphere")
    m = db.method("hier", N=32767, threads=2)
    est = m.estimate_bytes(m.levels(ico))
    need = est["stored"] + est["build"]
    assert est["bad_face"] == -1 and need > 30 * 2**30
    have = memory.available_bytes()
    with pytest.raises(InsufficientMemoryError) as e:
        m.check_memory(m.levels(ico), available=min(have, need - 1))
    assert f"({need:,} bytes)" in str(e.value) and "hier at N = 32767" in str(e.value)
    if need > have:  # the real case, unpatched
        with pytest.raises(InsufficientMemoryError, match=f"only .*{have // 2**30}"):
            m.prepare(ico)
        assert m.memory_bytes() == 0


@pytest.mark.parametrize("name", ["hier", "hierstore"])
@pytest.mark.parametrize("N", [1, 9, "per-face"])
def test_hier_estimate_bounds_what_is_held(name, N):
    """The stored estimate is what the built tracer holds beyond the scene (its nodes,
    ranges, records, BVH and hierstore's grid), to within the BVH's slack."""
    scene = shared_scene("pottery")
    levels = (np.random.default_rng(3).integers(1, 13, scene.num_faces).astype(np.int32)
              if N == "per-face" else N)
    m = db.method(name, N=levels, threads=1)
    est = m.estimate_bytes(m.levels(scene))
    m.prepare(scene)
    held = m.memory_bytes() - scene.core.memory_bytes()
    assert held <= est["stored"] <= held + 64 * scene.num_faces
    assert est["build"] > 0


def test_hierstore_and_cache_refuse_on_a_small_machine(monkeypatch):
    monkeypatch.setattr(memory, "available_bytes", lambda: 1000)
    ico = db.scene("icosphere")
    hs = db.method("hierstore", N=64, threads=1)
    with pytest.raises(HierStoreMemoryError, match=r"hierstore at N = 64 .* only 0\.00 GiB "
                                                   r"\(1,000 bytes\) is available"):
        hs.prepare(ico)
    assert hs.memory_bytes() == 0
    c = db.method("cache", N=16, threads=1, budget_mb=1.0)
    with pytest.raises(InsufficientMemoryError, match=r"cache at N = 16 .* \(1,000 bytes\)"):
        c.prepare(ico)
    assert c.memory_bytes() == 0
    h = db.method("hier", N=16, threads=1)
    with pytest.raises(InsufficientMemoryError, match=r"hier at N = 16"):
        h.prepare(ico)


def test_cache_estimate_is_its_arena():
    from dispbench.methods.cache._cache import face_cache_bytes

    ico = db.scene("icosphere")
    m = db.method("cache", N=16, threads=2, budget_mb=1.0)
    st = m.prepare(ico)
    per = st.extra["faces_per_thread"]
    assert st.extra["arena_bytes"] == 2 * face_cache_bytes(ico.num_faces, 16, per)


def test_hier_max_leaf_comes_from_the_binding():
    from dispbench.methods.hier import _hier
    from dispbench.methods.hier.method import MAX_LEAF
    from dispbench.methods.hierstore import _hierstore

    assert MAX_LEAF == _hier.MAX_LEAF == _hierstore.MAX_LEAF == 64
    with pytest.raises(ValueError, match=r"leaf: must be in \[1, 64\]"):
        db.method("hier", leaf=65)


_INTERRUPT = textwrap.dedent("""
    import os, signal, threading, time
    import dispbench as db
    # Python's own Ctrl-C handler, whatever was inherited: a shell starts background jobs
    # with SIGINT ignored, and Python then installs none (a suite run under nohup or & failed
    # here with the build running to its end).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    ico = db.scene("icosphere")
    m = db.method("{name}", N=4096, threads=1)
    sent = []
    def kick():
        time.sleep(1.0)
        sent.append(time.perf_counter())
        os.kill(os.getpid(), signal.SIGINT)
    threading.Thread(target=kick, daemon=True).start()
    t0 = time.perf_counter()
    try:
        m.prepare(ico)
        print("finished", time.perf_counter() - t0)
    except KeyboardInterrupt:
        print("interrupted", time.perf_counter() - sent[0], m.memory_bytes())
    m2 = db.method("{name}", N=8, threads=1)
    m2.prepare(ico)
    print("again", int(m2.trace([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]]).hit[0]))
""")


@pytest.mark.parametrize("name", ["hier", "hierstore"])
def test_a_long_build_stops_on_ctrl_c(name):
    """SIGINT during a hier build at N = 4096 (tens of seconds on one core) raises
    KeyboardInterrupt within a couple of seconds, leaves the method unprepared, and the
    process can build again. Run in a subprocess so that a failure cannot hang pytest."""
    r = subprocess.run([sys.executable, "-c", _INTERRUPT.format(name=name)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.split("\n")
    assert lines[0].startswith("interrupted"), r.stdout
    word, delay, held = lines[0].split()
    assert word == "interrupted", r.stdout
    # Generous for a loaded machine: the kernel polls its flag every leaf, the binding every
    # 50 ms; the build itself would run on for tens of seconds.
    assert float(delay) < 5.0 and int(held) == 0
    assert lines[1] == "again 1"
