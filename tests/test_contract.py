"""The Method contract, run by the testing kit (``dispbench.testing``) on every registered
method, built-in or plugged in (tests/conftest.py adds ``vertexflat`` through an entry
point), with no edits here: what each method is tested with comes from its class attributes
(``smoke_params``, ``bad_params``, ``direct_agreement``, ``concurrent_trace``). Every field of
the hits is compared with ``direct`` and with the kit's brute-force oracle, and each method is
traced from two threads at once (tests/test_testing_kit.py checks that the kit fails mutants
of a correct plug-in)."""

from __future__ import annotations

import numpy as np
import pytest

from dispbench.harness.suite import knob_of
from dispbench.methods import registry
from dispbench.methods.base import LevelMethod
from dispbench.testing import CHECKS, MethodCheckError, check_method, iter_checks

METHODS = registry.names()


def test_the_example_plugin_is_discovered():
    assert "vertexflat" in METHODS
    assert {"direct"} <= set(METHODS)


@pytest.mark.parametrize("check", list(CHECKS))
@pytest.mark.parametrize("name", METHODS)
def test_contract(name, check):
    runs = dict(iter_checks(name))
    runs[check]()


def test_check_method_runs_every_check_and_takes_overrides():
    assert check_method("direct", N=2, only=("attributes", "agrees_with_direct")) == [
        "attributes", "agrees_with_direct"]
    with pytest.raises(ValueError, match="unknown check"):
        check_method("direct", only=("nope",))


class _OnlyEight(LevelMethod):
    """A plug-in accepting only N = 8: it passes when its smoke_params say so."""

    name = "only8"
    description = "direct that refuses every N but 8"
    smoke_params = {"N": 8}
    bad_params = ({"N": 4},)

    def __init__(self, N=8, threads=0, **unknown):
        super().__init__(N=N, threads=threads, **unknown)
        if self.N != 8:
            raise ValueError(f"N: only8 accepts only N = 8, got {N!r}")
        self._inner = registry.create("direct", N=8, threads=self.threads)

    def prepare(self, scene):
        self.scene = scene
        return self._inner.prepare(scene)

    def _trace(self, rays):
        return self._inner._trace(rays)

    def memory_bytes(self):
        return self._inner.memory_bytes()


def test_a_plugin_that_accepts_only_one_level_passes():
    assert check_method(_OnlyEight) == list(CHECKS)


class _Shifted(_OnlyEight):
    """Reports every hit a little late: the agreement check must catch it."""

    name = "shifted"

    def _trace(self, rays):
        h = self._inner._trace(rays)
        h.t = np.where(h.hit, h.t * 1.01, h.t)
        return h


class _Lenient(_OnlyEight):
    """Accepts the parameter set it declares bad: the bad-input check must catch it."""

    name = "lenient"

    def __init__(self, N=8, threads=0, **unknown):
        LevelMethod.__init__(self, N=N, threads=threads, **unknown)
        self._inner = registry.create("direct", N=8, threads=self.threads)


def test_the_kit_catches_a_wrong_method():
    with pytest.raises(MethodCheckError, match="agrees_with_direct"):
        check_method(_Shifted, only=("agrees_with_direct",))
    with pytest.raises(MethodCheckError, match=r"bad_input.*\{'N': 4\} were accepted"):
        check_method(_Lenient, only=("bad_input",))


def test_unknown_names_raise_listing_the_known_ones():
    for fn in (registry.get, knob_of, registry.unregister):
        with pytest.raises(ValueError, match=r"unknown method 'drect'; known: direct"):
            fn("drect")
    with pytest.raises(TypeError):
        check_method(42)
