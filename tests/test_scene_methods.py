"""Every named scene traces with every registered method: a handful of primary rays at the
method's ``smoke_params``, with hits on valid faces and no walk overruns."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db
from dispbench.datasets import SCENES
from dispbench.datasets.raysets import make_rays
from dispbench.methods import registry

from conftest import shared_scene


@pytest.fixture(scope="module")
def scenes():
    return {name: shared_scene(name) for name in SCENES}


# Embree's own tessellation of the two largest meshes takes seconds at the smoke level: in CI's
# slow run, not in the default one (the default run's time budget).
SLOW = {("terrain", "embreesubdiv"), ("bunny", "embreesubdiv")}


def _cases() -> list:
    return [pytest.param(n, m, marks=pytest.mark.slow) if (n, m) in SLOW else (n, m)
            for n in sorted(SCENES) for m in registry.names()]


@pytest.mark.parametrize("name, method", _cases())
def test_scene_traces_with_method(scenes, name, method):
    scene = scenes[name]
    m = db.method(method, **{**registry.get(method).smoke_params, "threads": 2})
    m.prepare(scene)
    rays = make_rays("primary", scene, width=16, height=12)
    h = m.trace(rays)
    assert h.stats.get("overruns", 0) == 0, h.stats
    assert h.hit.sum() >= 10, f"{method} on {name}: {h.hit.sum()} of {len(rays)} rays hit"
    assert np.all((h.prim[h.hit] >= 0) & (h.prim[h.hit] < scene.num_faces))
    assert np.all(np.isfinite(h.t[h.hit]))
