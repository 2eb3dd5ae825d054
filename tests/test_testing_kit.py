"""The testing kit must catch wrong plug-ins: mutants of a correct one (``direct`` wrapped in a
Method subclass whose Hits are corrupted field by field) each fail ``check_method``, with a
message naming the method, the check and the first offending ray; the unmutated wrapper
passes every check. Also: the kit's brute-force oracle against the test suite's own."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from dispbench.harness import oracle
from dispbench.methods import registry
from dispbench.methods.base import BuildStats, Hits, LevelMethod
from dispbench.testing import CHECKS, MethodCheckError, check_method, kit_rays, kit_scene

import brute


class Wrapped(LevelMethod):
    """``direct`` at the same N, its Hits passed through ``corrupt``."""

    name = "wrapped"
    description = "direct, wrapped (the kit's mutant tests)"
    concurrent_trace = True

    def prepare(self, scene):
        self._inner = registry.create("direct", N=self.N, threads=self.threads)
        stats = self._inner.prepare(scene)
        self.scene = scene
        return stats

    def _trace(self, rays):
        return self.corrupt(self.inner_trace(rays), rays)

    def inner_trace(self, rays):
        return self._inner._trace(rays)

    def corrupt(self, h: Hits, rays) -> Hits:
        return h

    def memory_bytes(self):
        return self._inner.memory_bytes()


def mutant(label: str, fn=None, **attrs):
    """A Wrapped subclass whose corrupt(h, rays) applies ``fn`` to the hits' arrays."""
    body = dict(attrs, name=label)
    if fn is not None:
        def corrupt(self, h, rays, fn=fn):
            fn(self, h, rays)
            return h
        body["corrupt"] = corrupt
    return type(f"Mutant_{label}", (Wrapped,), body)


def _on_hits(field, value):
    def fn(self, h, rays):
        hit = h.hit
        a = getattr(h, field)
        a[hit] = value(self, h, rays)[hit] if callable(value) else value
    return fn


def _face_normal(self, h, rays):
    p = self.scene.vertices[self.scene.faces[np.maximum(h.prim, 0)]]
    g = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return g / np.linalg.norm(g, axis=1, keepdims=True)


def _ignore_t_max(self, rays):
    return self._inner.trace(rays.origins, rays.directions, rays.t_min, None)


def _ignore_t_min(self, rays):
    return self._inner.trace(rays.origins, rays.directions, None, rays.t_max)


def _int64_counter(self, h, rays):
    h.counters["cells"] = h.counters["cells"].astype(np.int64)


def _racy_trace(self, rays):
    # Scratch state on the object, read back after yielding the GIL: two calls at once mix.
    self._scratch = self._inner._trace(rays)
    time.sleep(0.002)
    return self._scratch


def _stale_update(self, scene, faces):
    self.scene = scene  # the inner tracer still traces the old scene
    return BuildStats()


def _unchecked_update(self, scene, faces=None):
    return self.prepare(scene)  # never refuses a stale faces


MUTANTS = {
    # the list
    "bary_swapped": mutant("bary_swapped", lambda s, h, r: h.bary.__setitem__(
        slice(None), h.bary[:, ::-1].copy())),
    "bary_zeroed": mutant("bary_zeroed", _on_hits("bary", 0.0)),
    "normal_negated": mutant("normal_negated", lambda s, h, r: h.normal.__imul__(-1)),
    "normal_not_unit": mutant("normal_not_unit", lambda s, h, r: h.normal.__imul__(1.001)),
    "one_face": mutant("one_face", _on_hits("prim", 0)),
    "face_off_by_one": mutant("face_off_by_one", _on_hits(
        "prim", lambda s, h, r: (h.prim + 1) % s.scene.num_faces)),
    "beyond_t_max": mutant("beyond_t_max", inner_trace=_ignore_t_max),
    # one more per field
    "t_as_distance": mutant("t_as_distance", _on_hits(
        "t", lambda s, h, r: h.t * np.linalg.norm(r.directions, axis=1))),
    "faces_renumbered": mutant("faces_renumbered", _on_hits(
        "prim", lambda s, h, r: s.scene.num_faces - 1 - h.prim)),
    "bary_a_b": mutant("bary_a_b", _on_hits(
        "bary", lambda s, h, r: np.stack([1 - h.bary.sum(axis=1), h.bary[:, 0]], axis=1))),
    "normal_of_base_face": mutant("normal_of_base_face", _on_hits("normal", _face_normal)),
    "counter_int64": mutant("counter_int64", _int64_counter),
    "miss_t_1e37": mutant("miss_t_1e37", lambda s, h, r: h.t.__setitem__(~h.hit, 1e37)),
    "miss_normal_nan": mutant("miss_normal_nan",
                              lambda s, h, r: h.normal.__setitem__(~h.hit, np.nan)),
    "before_t_min": mutant("before_t_min", inner_trace=_ignore_t_min),
    "racy_scratch": mutant("racy_scratch", inner_trace=_racy_trace),
    # updates: one keeps the old build, one skips Method.update's check of faces
    "stale_update": mutant("stale_update", _update=_stale_update),
    "unchecked_update": mutant("unchecked_update", update=_unchecked_update),
}

# The check meant to catch each mutant (check_method as a whole stops at the first failure,
# which may be an earlier check: a renumbered face also shows in the normal's orientation).
CAUGHT_BY = {
    "bary_swapped": "agrees_with_direct", "bary_zeroed": "agrees_with_direct",
    "normal_negated": "hits_contract", "normal_not_unit": "hits_contract",
    "one_face": "agrees_with_direct", "face_off_by_one": "agrees_with_direct",
    "beyond_t_max": "t_range", "t_as_distance": "agrees_with_direct",
    "faces_renumbered": "agrees_with_direct", "bary_a_b": "agrees_with_direct",
    "normal_of_base_face": "agrees_with_direct", "counter_int64": "hits_contract",
    "miss_t_1e37": "hits_contract", "miss_normal_nan": "hits_contract",
    "before_t_min": "t_range", "racy_scratch": "concurrent",
    "stale_update": "update", "unchecked_update": "update",
}


def test_the_unmutated_wrapper_passes_every_check():
    assert check_method(Wrapped) == list(CHECKS)


@pytest.mark.parametrize("label", list(MUTANTS))
def test_check_method_fails_the_mutant(label):
    with pytest.raises(MethodCheckError) as err:
        check_method(MUTANTS[label])
    msg = str(err.value)
    assert msg.startswith(f"Mutant_{label} ({label}), check '"), msg
    if label not in ("racy_scratch", "counter_int64", "unchecked_update"):  # not a ray's
        assert "first offending ray" in msg, msg
    check = CAUGHT_BY[label]
    with pytest.raises(MethodCheckError, match=f"^Mutant_{label} \\({label}\\), check "
                       f"'{check}'"):
        check_method(MUTANTS[label], only=(check,))


@pytest.mark.parametrize("label", ["bary_swapped", "one_face", "face_off_by_one",
                                   "normal_of_base_face", "t_as_distance"])
def test_the_brute_force_oracle_alone_catches_the_field_mutants(label):
    with pytest.raises(MethodCheckError, match="agrees_with_brute_force.*brute force at N"):
        check_method(MUTANTS[label], only=("agrees_with_brute_force",))


def test_a_racy_plugin_passes_when_it_does_not_claim_concurrent_traces():
    # concurrent_trace = False: Method.trace runs one call at a time, so the scratch is safe.
    safe = mutant("racy_serialized", inner_trace=_racy_trace, concurrent_trace=False)
    assert check_method(safe, only=("concurrent",)) == ["concurrent"]


def test_a_plugin_that_refuses_concurrent_calls_passes():
    class Refusing(Wrapped):
        name = "refusing"

        def _trace(self, rays):
            if not self._gate.acquire(blocking=False):
                raise RuntimeError("refusing: concurrent trace calls are not supported")
            try:
                return _racy_trace(self, rays)
            finally:
                self._gate.release()

        def prepare(self, scene):
            self._gate = threading.Lock()
            return super().prepare(scene)

    assert check_method(Refusing, only=("concurrent",)) == ["concurrent"]


def test_the_oracle_agrees_with_the_test_suites_brute_force():
    sc, rays = kit_scene(), kit_rays(200, seed=3)
    o, d = rays.origins, rays.directions
    for N in (1, 3, 8):
        got = oracle.first_hits(oracle.micro_surface(sc, N), rays)
        tris, face_of, corner_bary = brute.micro_mesh(sc, N)
        t, idx = brute.brute_force(tris, o, d)
        hit = idx >= 0
        np.testing.assert_array_equal(got.prim, np.where(hit, face_of[idx], -1))
        np.testing.assert_allclose(got.t, t, rtol=1e-12)
        # barycentrics and normal of brute's triangle at the hit point
        T = tris[idx[hit]]
        p = o[hit] + t[hit, None] * d[hit]
        e = np.stack([T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]], axis=2)      # (k, 3, 2)
        uv = np.linalg.solve(np.einsum("kdi,kdj->kij", e, e),
                             np.einsum("kdi,kd->ki", e, p - T[:, 0])[..., None])[..., 0]
        w = np.concatenate([1 - uv.sum(1, keepdims=True), uv], axis=1)
        bary = np.einsum("kq,kqb->kb", w, corner_bary[idx[hit]])[:, 1:]
        np.testing.assert_allclose(got.bary[hit], bary, atol=1e-9)
        nrm = np.cross(e[:, :, 0], e[:, :, 1])
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        np.testing.assert_allclose(got.normal[hit], nrm, atol=1e-9)
        assert np.all(got.bary[~hit] == 0) and np.all(got.normal[~hit] == 0)


def test_the_oracle_honours_t_min_and_t_max():
    sc, rays = kit_scene(), kit_rays(100, seed=4)
    s = oracle.micro_surface(sc, 4)
    full = oracle.first_hits(s, rays)
    hit = full.prim >= 0
    cut = oracle.first_hits(s, type(rays).make(rays.origins, rays.directions, 0,
                                               np.where(hit, full.t, 1.0)))
    np.testing.assert_array_equal(cut.t[hit], full.t[hit])  # closed interval
    cut = oracle.first_hits(s, type(rays).make(rays.origins, rays.directions, 0,
                                               np.where(hit, 0.5 * full.t, 1.0)))
    assert not cut.hit[hit].any()
