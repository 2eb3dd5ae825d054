"""Shared fixtures, and the example plug-in method registered through an entry point.

The entry point is declared by a throwaway ``.dist-info`` folder put on ``sys.path`` before
collection, exactly as an installed external package would declare it, so the registry's
entry-point path is exercised and the contract tests pick the method up with no edits.
"""

from __future__ import annotations

import json
import sys
import tempfile
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))  # tests/brute.py and tests/plugin_example/

_dist = Path(tempfile.mkdtemp(prefix="dispbench-plugin-"))
_info = _dist / "dispbench_example_plugin-0.1.dist-info"
_info.mkdir()
(_info / "METADATA").write_text(
    "Metadata-Version: 2.1\nName: dispbench-example-plugin\nVersion: 0.1\n"
)
(_info / "entry_points.txt").write_text(
    "[dispbench.methods]\nvertexflat = plugin_example.vertexflat:VertexFlat\n"
)
sys.path.insert(0, str(_dist))


@pytest.fixture(scope="session")
def rng_seed() -> int:
    """The seed every randomised test derives its generator from."""
    return 20001


@cache
def _shared_scene(name: str, params: str):
    from dispbench.datasets import make_scene

    return make_scene(name, **json.loads(params))


def shared_scene(name: str, **params: Any):
    """The named scene built once per test session, for tests that only read it: a build
    computes tight per-face bounds (up to about a second for a smooth or noisy scene), and a
    Scene's arrays are read-only, so sharing one cannot leak a change between tests (its
    ``meta`` dict is not: a test that edits it builds its own scene)."""
    return _shared_scene(name, json.dumps(params, sort_keys=True))


def sphere_rays(n: int, seed: int, radius: float = 2.5, spread: float = 0.7):
    """Seeded rays from a sphere of ``radius`` toward random points near the origin."""
    rng = np.random.default_rng(seed)
    o = rng.normal(size=(n, 3))
    o = radius * o / np.linalg.norm(o, axis=1, keepdims=True)
    d = rng.normal(size=(n, 3)) * spread - o
    return o, d


def inside_rays(n: int, seed: int, half_width: float = 0.45):
    """Seeded rays from inside the unit icosphere's displaced surface: half from the centre,
    half from uniform points in a cube of ``half_width`` (so most are not radial)."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    o = np.zeros((n, 3))
    o[n // 2:] = rng.uniform(-half_width, half_width, size=(n - n // 2, 3))
    return o, d


def assert_clean_walk(hits) -> None:
    """Every direct trace must report zero walk overruns (a cut walk is a bug, never a miss)."""
    assert hits.stats.get("overruns", 0) == 0, hits.stats


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    """A test that meets a method unavailable on this machine (its optional native library,
    e.g. the system Embree 3, is not installed: ``MethodUnavailableError``) is reported as
    skipped with the reason, not failed: every test that runs over the registry then passes
    without the optional libraries."""
    from dispbench.methods.registry import MethodUnavailableError

    rep = yield
    if call.excinfo is not None and call.excinfo.errisinstance(MethodUnavailableError):
        rep.outcome = "skipped"
        rep.longrepr = (str(item.path), item.location[1] or 0,
                        f"Skipped: {call.excinfo.value}")
        if hasattr(rep, "wasxfail"):
            del rep.wasxfail
    return rep
