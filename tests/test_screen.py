"""N="screen": per-face levels from the scene's camera so that micro-edges subtend about a
pixel (datasets/screen.py), checked against its own definition recomputed here, and traced
bitwise as the same per-face levels given explicitly."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dispbench as db
from dispbench.datasets import Scene
from dispbench.datasets.screen import SCREEN_CAP, screen_levels
from dispbench.harness.testing import _same_hits

SEED = 7


def _scene() -> Scene:
    return db.scene("icosphere", subdivisions=1)


def _pixel_angle(scene: Scene, size=(640, 480)) -> float:
    return 2 * math.tan(math.radians(scene.meta["camera"]["fov_deg"]) / 2) / size[1]


def test_micro_edges_subtend_at_most_a_pixel_and_not_much_less() -> None:
    sc = _scene()
    N = screen_levels(sc)
    assert N.shape == (sc.num_faces,) and N.dtype == np.int32
    S = sc.vertices[sc.faces] * 1.0  # the sphere displacement keeps the unit vertices
    L = np.max(np.linalg.norm(S - np.roll(S, 1, axis=1), axis=2), axis=1)
    eye = np.asarray(sc.meta["camera"]["eye"])
    cen = S.mean(axis=1)
    d = np.linalg.norm(cen - eye, axis=1) - np.linalg.norm(S - cen[:, None], axis=2).max(axis=1)
    px = _pixel_angle(sc)
    assert np.all(L / (N * d) <= px * (1 + 1e-12))
    big = N > 1
    assert np.all(L[big] / ((N[big] - 1) * d[big]) > px)  # the least level that does
    # Nearer faces get finer levels.
    order = np.argsort(d)
    assert N[order[0]] >= N[order[-1]] and N[order[0]] > N[order[-1]]


def test_size_and_cap_and_camera_override() -> None:
    sc = _scene()
    small = screen_levels(sc, size=(64, 48))
    assert np.all(small <= screen_levels(sc))
    assert screen_levels(sc, cap=3).max() <= 3
    far = {"eye": [0.0, -1e6, 0.0], "fov_deg": 40.0}
    assert np.all(screen_levels(sc, camera=far) == 1)
    assert screen_levels(sc, camera={"eye": [0, 0, 0.9], "fov_deg": 40}).max() == SCREEN_CAP


@pytest.mark.parametrize("name", ["direct", "hier", "pretess"])
def test_screen_traces_as_the_explicit_levels(name: str) -> None:
    base = _scene()
    sc = Scene(base.vertices, base.faces, base.normals, displacement=base.displacement,
               name=base.name, meta={**base.meta, "image_size": (160, 120)})
    rays = db.rays("primary", sc, width=48, height=36)
    m = db.method(name, N="screen", threads=1)
    stats = m.prepare(sc)
    levels = screen_levels(sc)
    assert stats.micro_triangles == int(np.sum(levels.astype(np.int64) ** 2))
    assert m.config()["N"] == "screen"
    ref = db.method(name, N=levels, threads=1)
    ref.prepare(sc)
    assert _same_hits(m.trace(rays), ref.trace(rays), counters=False) is None


def test_screen_refusals() -> None:
    sc = _scene()
    bare = Scene(sc.vertices, sc.faces, sc.normals, displacement=sc.displacement)
    m = db.method("direct", N="screen", threads=1)
    with pytest.raises(ValueError, match="camera"):
        m.prepare(bare)
    for bad in ("Screen", "adaptive", "4"):
        with pytest.raises(ValueError, match="N"):
            db.method("direct", N=bad)
    with pytest.raises(ValueError, match="fov_deg"):
        screen_levels(sc, camera={"eye": [0, 0, 5], "fov_deg": 180})
