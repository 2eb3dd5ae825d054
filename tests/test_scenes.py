"""The named scenes: sizes from the paper, construction, metadata, conservative bounds,
face-consistent normals, determinism, and the on-disk cache."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from dispbench.datasets import SCENES, Camera, make_scene
from dispbench.datasets.scenes import cache

from conftest import shared_scene

# Cheap parameters for the scenes whose defaults are large; sizes are checked at defaults below.
SMALL = {"terrain": {"cells": 20}}


@pytest.fixture(scope="module", autouse=True)
def _cache_dir(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DISPBENCH_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.fixture(scope="module")
def scenes():
    return {name: shared_scene(name, **SMALL.get(name, {})) for name in SCENES}


@pytest.fixture(scope="module")
def terrain():
    return shared_scene("terrain")


def test_paper_sizes(scenes, terrain) -> None:
    assert scenes["pottery"].num_faces == 4680
    assert scenes["pottery"].meta["N"] == 80
    assert terrain.num_faces == 235 * 235 * 2 == 110_450
    cs = terrain.vertices[1, 0] - terrain.vertices[0, 0]
    assert cs == 30.0
    N = terrain.meta["N_per_face"]
    assert N.shape == (terrain.num_faces,) and N.dtype == np.int32
    assert N.min() >= 1 and N.max() == 3162 == terrain.meta["N_cap"]
    assert scenes["bunny"].num_faces == 56_172
    assert scenes["icosphere-smooth"].num_faces == scenes["bumpy"].num_faces == 20


def test_terrain_levels_fall_with_distance(terrain) -> None:
    eye = np.asarray(terrain.meta["camera"]["eye"])
    cen = terrain.vertices[terrain.faces].mean(axis=1)
    d = np.linalg.norm(cen[:, :2] - eye[:2], axis=1)
    N = terrain.meta["N_per_face"]
    near, far = N[d < 60].min(), N[d > 3000].max()
    assert near > 10 * far
    # About one pixel per micro-triangle leg: N * distance ~ cell / pixel angle (capped).
    pixel = 2 * math.tan(math.radians(terrain.meta["camera"]["fov_deg"]) / 2) / 480
    mid = (d > 500) & (d < 2000)
    ratio = N[mid] * d[mid] / (30.0 / pixel)
    assert 0.8 < np.median(ratio) < 1.25


@pytest.mark.parametrize("name", sorted(SCENES))
def test_scene_metadata(scenes, name: str) -> None:
    sc = scenes[name]
    m = sc.meta
    for key in ("camera", "light", "closed", "reference"):
        assert key in m, key
    Camera(**m["camera"]).rays(4, 3)  # a valid camera
    assert len(m["light"]) == 3
    if m["closed"]:
        assert len(m["inside_point"]) == 3
        base = trimesh.Trimesh(sc.vertices, sc.faces, process=False)
        assert base.is_watertight
        assert base.contains(np.asarray([m["inside_point"]]))[0]
        # Deeper than the displacement can push the surface: the point stays inside.
        depth = np.linalg.norm(sc.vertices - m["inside_point"], axis=1).min()
        reach = max(np.abs(sc.h_lo).max(), np.abs(sc.h_hi).max()) * np.linalg.norm(
            sc.normals, axis=1).max()
        assert depth > reach


# terrain (eye height) and texture-plane (a close oblique view that fills the image) are
# framed on purpose to crop.
@pytest.mark.parametrize("name", sorted(set(SCENES) - {"terrain", "texture-plane"}))
def test_camera_frames_the_object(scenes, name: str) -> None:
    """Every base vertex projects inside a 4:3 image of the scene's camera."""
    sc = scenes[name]
    cam = sc.meta["camera"]
    eye = np.asarray(cam["eye"])
    fwd = np.asarray(cam["target"]) - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, cam["up"])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    rel = sc.vertices - eye
    z = rel @ fwd
    assert (z > 0).all()
    half = math.tan(math.radians(cam["fov_deg"]) / 2)
    assert (np.abs(rel @ up / z) < half).all()
    assert (np.abs(rel @ right / z) < half * 4 / 3).all()


@pytest.mark.parametrize("name", sorted(SCENES))
def test_bounds_conservative(scenes, name: str) -> None:
    sc = scenes[name]
    rng = np.random.default_rng(0)
    F = sc.num_faces
    fid = rng.choice(F, size=min(F, 300), replace=False).astype(np.int32)
    b = np.concatenate([rng.dirichlet([1.0, 1.0, 1.0], size=200), np.eye(3),
                        [[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.5, 0.0, 0.5]]])
    h = sc.heights(np.repeat(fid, len(b)), np.tile(b, (len(fid), 1))).reshape(len(fid), -1)
    assert (h >= sc.h_lo[fid, None]).all() and (h <= sc.h_hi[fid, None]).all()


@pytest.mark.parametrize("name", sorted(SCENES))
def test_normals_face_consistent(scenes, name: str) -> None:
    sc = scenes[name]
    p = sc.vertices[sc.faces]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    for c in range(3):
        assert (np.einsum("ij,ij->i", sc.normals[sc.faces[:, c]], fn) > 0).all()


@pytest.mark.parametrize("name", sorted(SCENES))
def test_deterministic(scenes, name: str) -> None:
    again = make_scene(name, use_cache=False, **SMALL.get(name, {}))
    assert again.key == scenes[name].key and again.name == scenes[name].name


def test_names_encode_parameters(scenes) -> None:
    a = scenes["pottery"]
    b = make_scene("pottery", use_cache=False, seed=4)
    assert a.name != b.name and a.key != b.key


def test_cache_hit_and_invalidation(tmp_path, monkeypatch) -> None:
    # The icosphere: the cache's logic is the same for every family, and its build is instant
    # (a bumpy scene's bounds took a second or more per build, three builds here).
    monkeypatch.setenv("DISPBENCH_CACHE", str(tmp_path))
    a = make_scene("icosphere", radius=0.9)
    files = sorted((tmp_path / "scenes").glob("icosphere-*.npz"))
    assert len(files) == 1
    # A second call loads the file: poison it with a stale key and it is rebuilt, not trusted.
    b = make_scene("icosphere", radius=0.9)
    assert b.key == a.key and b.name == a.name and b.meta == a.meta
    with np.load(files[0]) as z:
        data = dict(z)
    data["key"] = np.array("0" * 16)
    np.savez(files[0], **data)
    with pytest.warns(RuntimeWarning, match="scene cache"):
        assert cache.load(files[0]) is None
    with pytest.warns(RuntimeWarning, match="rebuilding it"):
        assert make_scene("icosphere", radius=0.9).key == a.key
    # A changed parameter (even to a default-equivalent call) maps to its own file.
    c = make_scene("icosphere", radius=0.8)
    assert c.key != a.key
    assert len(list((tmp_path / "scenes").glob("icosphere-*.npz"))) == 2
    fn = SCENES["icosphere"]
    assert cache.cache_path("icosphere", cache.full_params(fn, {}), fn) == \
        cache.cache_path("icosphere", cache.full_params(fn, {"radius": 1.0}), fn)
    # The generator's source is part of the key: an edited generator misses the cache.
    assert cache.params_key("bumpy", {}, "a") != cache.params_key("bumpy", {}, "b")


def test_cache_keeps_meta_arrays(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("DISPBENCH_CACHE", str(tmp_path))
    a = make_scene("terrain", cells=8)
    b = make_scene("terrain", cells=8)
    np.testing.assert_array_equal(a.meta["N_per_face"], b.meta["N_per_face"])
    assert b.meta["N_per_face"].dtype == np.int32


def test_unreadable_mesh_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"mesh file .*nope\.obj.*cannot be read \(no such"):
        make_scene("bunny", use_cache=False, path=str(tmp_path / "nope.obj"))
    bad = tmp_path / "garbage.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01")
    with pytest.raises(ValueError, match=r"mesh file .*garbage\.ply.*cannot be read"):
        make_scene("bunny", use_cache=False, path=str(bad))


def test_bad_scene_parameters() -> None:
    with pytest.raises(ValueError, match=r"scene 'pottery': .*'colour'"):
        make_scene("pottery", colour=1)
    with pytest.raises(ValueError, match=r"scene 'pottery': relief: must be a number in "
                                         r"\[0, 0.025\) \(below half the wall\), got 0.5"):
        make_scene("pottery", use_cache=False, relief=0.5)
    with pytest.raises(ValueError, match=r"unknown scene 'teapot'"):
        make_scene("teapot")


def test_every_scene_parameter_is_checked() -> None:
    """Each keyword parameter of each built-in scene has a checker (``checked_params``), its
    default passes it, and a value of the wrong type is refused naming the scene and the
    parameter, before anything is built."""
    import inspect

    from dispbench.datasets.scenes import SCENES

    for name, fn in SCENES.items():
        spec = fn.param_spec
        for p in inspect.signature(fn).parameters.values():
            assert p.name in spec, f"{name}: {p.name} is not checked"
            if p.default is not None:
                spec[p.name](p.name, p.default)
            with pytest.raises(ValueError, match=rf"scene '{name}': {p.name}: "):
                make_scene(name, use_cache=False, **{p.name: object()})
