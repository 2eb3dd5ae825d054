"""Caches are keyed by everything that changes what is computed and are verified on load: a
truncated, empty, corrupt or edited cache file is reported and rebuilt, never trusted."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

import dispbench as db
from dispbench.datasets.scenes import cache, make_scene
from dispbench.harness import references, results
from dispbench.harness.runner import recompute_metrics
from dispbench.harness.suite import Named

REF_CFG = {"method": "direct", "N": 8}


@pytest.fixture
def cache_env(tmp_path, monkeypatch):
    """A private $DISPBENCH_CACHE."""
    monkeypatch.setenv("DISPBENCH_CACHE", str(tmp_path))
    return tmp_path


def _terrain(**kw):
    return make_scene("terrain", use_cache=False, cells=4, **kw)


@pytest.mark.parametrize("param, a, b", [("eye_height", 1.7, 80.0), ("fov_deg", 50.0, 30.0),
                                         ("width", 640, 320), ("height", 480, 240)])
def test_scene_key_covers_meta(param, a, b):
    sa, sb = _terrain(**{param: a}), _terrain(**{param: b})
    assert np.array_equal(sa.vertices, sb.vertices)  # the same mesh ...
    assert sa.key != sb.key                          # ... but another experiment
    assert sa.key == _terrain(**{param: a}).key      # and the key is deterministic
    rs = Named("primary", {"width": 8, "height": 8})
    assert (references.reference_path(Path("c"), sa, rs, REF_CFG)
            != references.reference_path(Path("c"), sb, rs, REF_CFG))


def test_scene_key_covers_meta_arrays_and_survives_the_cache(cache_env):
    s = db.scene("icosphere")
    v, f, n = s.vertices, s.faces, s.normals
    k1 = db.Scene(v, f, n, meta={"N_per_face": np.full(20, 4)}).key
    k2 = db.Scene(v, f, n, meta={"N_per_face": np.full(20, 5)}).key
    k3 = db.Scene(v, f, n, meta={"N_per_face": np.full(20, 4), "camera": (1, 2)}).key
    assert len({k1, k2, k3}) == 3
    t1 = make_scene("terrain", cells=4, eye_height=5.0)
    t2 = make_scene("terrain", cells=4, eye_height=5.0)  # from the cache
    assert t1.key == t2.key and t2.meta["camera"] == t1.meta["camera"]


def _cached_icosphere(cache_env) -> Path:
    make_scene("icosphere", subdivisions=1)
    (path,) = (cache_env / "scenes").glob("icosphere-*.npz")
    return path


def _corrupt(path: Path, how: str) -> None:
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "garbage":
        path.write_bytes(os.urandom(len(data)))
    elif how == "bitflip":
        b = bytearray(data)
        b[len(b) // 2] ^= 0xFF
        path.write_bytes(bytes(b))
    elif how == "edited":  # a valid npz whose vertices were changed, digest kept
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["vertices"] = arrays["vertices"] * 1.01
        np.savez(path, **arrays)
    elif how == "no-digest":  # an older cache file
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files if k != "digest"}
        np.savez(path, **arrays)


@pytest.mark.parametrize("how", ["truncated", "empty", "garbage", "bitflip", "edited", "no-digest"])
def test_corrupt_scene_cache_is_rebuilt(cache_env, how):
    path = _cached_icosphere(cache_env)
    good = make_scene("icosphere", subdivisions=1)
    _corrupt(path, how)
    with pytest.warns(RuntimeWarning, match=r"scene cache: .*rebuilding"):
        again = make_scene("icosphere", subdivisions=1)
    assert again.key == good.key and np.array_equal(again.vertices, good.vertices)
    # The rebuilt file was written back and now loads silently.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert make_scene("icosphere", subdivisions=1).key == good.key


def _obj(path: Path, z: float) -> None:
    """An octahedron stretched to height z, as an OBJ file."""
    v = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, z), (0, 0, -z)]
    f = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]
    path.write_text("".join(f"v {a} {b} {c}\n" for a, b, c in v)
                    + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))


def test_file_inputs_are_keyed_by_content(cache_env, tmp_path):
    mesh = tmp_path / "tet.obj"
    _obj(mesh, 1.0)
    a = make_scene("bunny", path=str(mesh), relief=0.001)
    _obj(mesh, 2.0)  # edited in place: same path, new content
    b = make_scene("bunny", path=str(mesh), relief=0.001)
    assert a.vertices[:, 2].max() != b.vertices[:, 2].max()
    assert a.key != b.key
    assert cache.file_digests({"path": str(mesh), "x": 1}).keys() == {"path"}


@pytest.fixture
def reference(tmp_path):
    scene = db.scene("icosphere", subdivisions=1)
    scene.meta.pop("reference", None)  # numeric: traced by direct, so prim is known
    rs = Named("primary", {"width": 8, "height": 8})
    ref = references.ensure(scene, rs, REF_CFG, tmp_path, threads=1)
    return scene, rs, ref


@pytest.mark.parametrize("how", ["truncated", "empty", "garbage", "bitflip", "edited", "no-digest"])
def test_corrupt_reference_is_regenerated(tmp_path, reference, how):
    scene, rs, ref = reference
    path = ref.path
    if how == "edited":  # a different reference answer in a valid file, digest kept
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["t"] = arrays["t"] * 0.5
        np.savez(path, **arrays)
    else:
        _corrupt(path, how)
    with pytest.raises(ValueError, match=str(path.name)):
        references.load(path)
    with pytest.warns(RuntimeWarning, match=r"reference cache: .*regenerating"):
        again = references.ensure(scene, rs, REF_CFG, tmp_path, threads=1)
    assert np.array_equal(again.t, ref.t) and np.array_equal(again.prim, ref.prim)
    assert again.digest == ref.digest
    references.load(path)  # valid again


def test_derived_set_follows_its_primary(tmp_path, reference):
    scene, rs, ref = reference
    shadow = Named("shadow", {"offset": 2e-3, "primary": dict(rs.params)})
    sh = references.ensure(scene, shadow, REF_CFG, tmp_path, threads=1)
    assert sh.source == ref.digest
    # A primary rewritten with other rays (a valid file with a matching digest) makes the
    # shadow set, built from the old hits, stale: it is regenerated.
    with np.load(ref.path) as z:
        arrays = {k: z[k] for k in z.files if k not in ("digest", "digest_of")}
    arrays["t"] = np.where(np.isfinite(arrays["t"]), arrays["t"] * 1.001, arrays["t"])
    arrays["digest_of"] = np.asarray(cache.digest_arrays(arrays))
    arrays["digest"] = np.asarray(cache.digest_arrays(arrays))
    np.savez(ref.path, **arrays)
    with pytest.warns(RuntimeWarning, match=r"made from another primary"):
        sh2 = references.ensure(scene, shadow, REF_CFG, tmp_path, threads=1)
    assert sh2.source == str(arrays["digest_of"]) != sh.source


def test_recompute_metrics_survives_a_truncated_raw_file(tmp_path, reference):
    scene, rs, ref = reference
    raw = tmp_path / "res" / "raw"
    raw.mkdir(parents=True)
    meta = np.asarray(json.dumps({"reference_path": str(ref.path), "scene_size": scene.size}))
    for key in ("good", "cut"):
        np.savez(raw / f"{key}.npz", t=ref.t, normal=ref.normal, meta=meta,
                 counter_cells=np.ones(len(ref.t), np.int32))
    data = (raw / "cut.npz").read_bytes()
    (raw / "cut.npz").write_bytes(data[: len(data) // 3])
    rows = [{"run_key": k, "status": "ok", "method": "direct", "hit_agreement": "0.5"}
            for k in ("good", "cut")]
    results.write_rows(tmp_path / "res" / "runs.csv", rows)
    with pytest.warns(RuntimeWarning) as rec:
        n, skipped = recompute_metrics(tmp_path / "res")
    assert n == 1
    assert skipped == {"unreadable raw or reference file": 1}
    msgs = [str(w.message) for w in rec]
    assert any("cut.npz" in m for m in msgs)
    by_key = {r["run_key"]: r for r in results.read_rows(tmp_path / "res" / "runs.csv")}
    assert float(by_key["good"]["hit_agreement"]) == 1.0  # rescored against itself
    assert by_key["cut"]["hit_agreement"] == "0.5"       # left as it was
