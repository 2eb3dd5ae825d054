"""The concurrency contract (Method docstring): one method object traced from several Python
threads gives, bitwise, the hits of the same calls made one after the other; prepare waits
for running traces and traces wait for a prepare. The cache reproducer is issue 21's: two
threads on one ``cache`` object gave hundreds of false misses in 20k rays."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

import dispbench as db
from dispbench.methods import registry
from dispbench.methods.base import LevelMethod
from dispbench.methods.direct import Direct

FIELDS = ("t", "prim", "bary", "normal")


def same(a, b) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in FIELDS)


def in_threads(fns, timeout: float = 60.0) -> list:
    """Run each zero-argument function in its own thread, started together; their results."""
    out: list = [None] * len(fns)
    errors: list = []
    start = threading.Barrier(len(fns))

    def run(k):
        try:
            start.wait()
            out[k] = fns[k]()
        except BaseException as e:  # noqa: BLE001 - re-raised below
            errors.append(e)

    ts = [threading.Thread(target=run, args=(k,)) for k in range(len(fns))]
    for t in ts:
        t.start()
    for t in ts:
        t.join(timeout)
    assert not any(t.is_alive() for t in ts), "threads did not finish (deadlock?)"
    if errors:
        raise errors[0]
    return out


def reproducer_rays():
    r = np.random.default_rng(0)
    return r.normal(size=(20000, 3)) * .2, r.normal(size=(20000, 3))


@pytest.mark.parametrize("keep", [False, True])
def test_issue_21_two_threads_on_one_cache_give_the_sequential_hits(keep):
    ico = db.scene("icosphere")
    m = db.method("cache", N=32, threads=2, budget_mb=1, keep=keep)
    m.prepare(ico)
    o, d = reproducer_rays()
    seq = m.trace(o, d)
    assert (~seq.hit).sum() <= 1  # the issue's sequential count
    out = in_threads([lambda: m.trace(o, d)] * 2)
    for h in out:
        assert same(h, seq), f"{(~h.hit).sum()} misses vs {(~seq.hit).sum()} sequentially"
    # (The counters depend on which worker thread took which rays, sequentially too.)


def test_the_cache_tracer_itself_takes_one_call_at_a_time():
    # Below the Method layer: the C++ object's own lock, not Method.trace's guard.
    ico = db.scene("icosphere")
    m = db.method("cache", N=32, threads=2, budget_mb=1)
    m.prepare(ico)
    o, d = reproducer_rays()
    t0, t1 = np.zeros(len(o)), np.full(len(o), np.inf)
    seq = m._tracer.trace(o, d, t0, t1, 2)
    out = in_threads([lambda: m._tracer.trace(o, d, t0, t1, 2)] * 3)
    for r in out:
        for f in FIELDS:
            np.testing.assert_array_equal(r[f], seq[f])


def test_a_concurrent_method_is_not_serialized():
    # Two calls must be inside _trace at the same moment to pass the barrier.
    class Meeting(Direct):
        name = "meeting"

        def _trace(self, rays):
            self.meet.wait()
            return super()._trace(rays)

    m = Meeting(N=4, threads=1)
    m.meet = threading.Barrier(2, timeout=20)
    m.prepare(db.scene("icosphere"))
    o, d = reproducer_rays()
    a, b = in_threads([lambda: m.trace(o[:100], d[:100]), lambda: m.trace(o[100:200],
                                                                              d[100:200])])
    assert len(a) == len(b) == 100


class Recording(LevelMethod):
    """direct inside, recording how many calls are in _trace and prepare at once."""

    name = "recording"
    description = "direct, recording overlapping calls"

    def __init__(self, **kw):
        super().__init__(**kw)
        self.inside = 0
        self.most = 0
        self.events: list[str] = []
        self.lock = threading.Lock()
        self.hold = threading.Event()
        self.hold.set()
        self.started = threading.Event()

    def _enter(self, what):
        with self.lock:
            self.inside += 1
            self.most = max(self.most, self.inside)
            self.events.append(f"{what}+")

    def _leave(self, what):
        with self.lock:
            self.inside -= 1
            self.events.append(f"{what}-")

    def prepare(self, scene):
        self._enter("prepare")
        try:
            self._inner = registry.create("direct", N=self.N, threads=1)
            stats = self._inner.prepare(scene)
            self.scene = scene
            return stats
        finally:
            self._leave("prepare")

    def _trace(self, rays):
        self._enter("trace")
        try:
            self.started.set()
            assert self.hold.wait(20)
            time.sleep(0.005)
            return self._inner._trace(rays)
        finally:
            self._leave("trace")

    def memory_bytes(self):
        return self._inner.memory_bytes()


def test_a_plugin_not_declaring_concurrent_traces_is_serialized():
    m = Recording(N=4, threads=1)
    m.prepare(db.scene("icosphere"))
    o, d = reproducer_rays()
    seq = m.trace(o[:300], d[:300])
    out = in_threads([lambda: m.trace(o[:300], d[:300])] * 4)
    assert m.most == 1
    assert all(same(h, seq) for h in out)


@pytest.mark.parametrize("concurrent", [False, True])
def test_prepare_waits_for_a_running_trace_and_traces_wait_for_prepare(concurrent):
    cls = type("Rec", (Recording,), {"concurrent_trace": concurrent, "name": "rec"})
    m = cls(N=4, threads=1)
    sc = db.scene("icosphere")
    m.prepare(sc)
    o, d = reproducer_rays()
    m.events.clear()
    m.hold.clear()
    m.started.clear()
    tracer = threading.Thread(target=lambda: m.trace(o[:50], d[:50]))
    tracer.start()
    assert m.started.wait(20)
    preparer = threading.Thread(target=lambda: m.prepare(sc))
    preparer.start()
    time.sleep(0.2)
    assert m.events == ["trace+"]  # prepare has not started while the trace runs
    late = threading.Thread(target=lambda: m.trace(o[:50], d[:50]))
    late.start()  # asks after prepare did: waits for it (prepare goes first)
    time.sleep(0.1)
    m.hold.set()
    for t in (tracer, preparer, late):
        t.join(20)
    assert m.events == ["trace+", "trace-", "prepare+", "prepare-", "trace+", "trace-"]


def test_nested_calls_on_one_object_do_not_wait_for_themselves():
    class Warm(Direct):
        name = "warm"

        def prepare(self, scene):
            stats = super().prepare(scene)  # a guarded prepare inside a guarded prepare
            self.trace(np.zeros((1, 3)), np.ones((1, 3)))  # and a trace inside it
            return stats

    m = Warm(N=4, threads=1)
    m.prepare(db.scene("icosphere"))
    assert m.trace(np.zeros((1, 3)), np.ones((1, 3))).hit.all()


def test_prepare_from_inside_a_concurrent_trace_is_refused():
    class Inside(Direct):
        name = "inside"

        def _trace(self, rays):
            self.prepare(self.scene)
            return super()._trace(rays)

    m = Inside(N=4, threads=1)
    m.prepare(db.scene("icosphere"))
    with pytest.raises(RuntimeError, match="prepare called from inside trace"):
        m.trace(np.zeros((1, 3)), np.ones((1, 3)))
