"""Your own model: mesh files, height-map files, face-varying uv across seams, and the public
API (rays, render, tessellate, Hits.to_pandas) and CLI on them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

import dispbench as db
from dispbench.datasets.images import load_height_image
from dispbench.harness.cli import main

from brute import brute_force, micro_mesh
from conftest import assert_clean_walk

R_MAJOR, R_MINOR = 1.0, 0.35


@pytest.fixture(autouse=True)
def _cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("DISPBENCH_CACHE", str(tmp_path / "cache"))


def torus_uv(major: int = 16, minor: int = 8) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A closed torus and its (F,3,2) face-varying uv (angles / 2 pi), with seams along
    u = 0 and v = 0 where one side's corners hold 1 and the other's 0."""
    m = trimesh.creation.torus(R_MAJOR, R_MINOR, major_sections=major, minor_sections=minor)
    v = m.vertices
    u = np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi) % 1.0
    w = np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1]) - R_MAJOR) / (2 * np.pi) % 1.0
    uv = np.stack([u, w], axis=1)[m.faces]
    for k in range(2):  # a face straddling a seam takes 1 instead of 0 on its low corners
        straddle = np.ptp(uv[:, :, k], axis=1) > 0.5
        low = straddle[:, None] & (uv[:, :, k] < 0.5)
        uv[:, :, k][low] += 1.0
    return m, uv


def write_soup_obj(path: Path, mesh: trimesh.Trimesh, corner_uv: np.ndarray) -> None:
    """An OBJ as modelling tools write one: vertices split wherever the uv differs."""
    soup = trimesh.Trimesh(mesh.vertices[mesh.faces].reshape(-1, 3),
                           np.arange(3 * len(mesh.faces)).reshape(-1, 3), process=False)
    soup.visual = trimesh.visual.TextureVisuals(uv=corner_uv.reshape(-1, 2))
    soup.export(path)


def write_png(path: Path, img: np.ndarray, bits: int = 8) -> None:
    """A greyscale PNG of ``img`` in [0, 1], row 0 at the bottom (as the loader reads it)."""
    top_first = img[::-1]
    if bits == 8:
        Image.fromarray(np.round(top_first * 255).astype(np.uint8), mode="L").save(path)
    else:
        Image.fromarray(np.round(top_first * 65535).astype(np.uint16)).save(path)


def random_image(seed: int, shape: tuple[int, int] = (12, 16)) -> np.ndarray:
    return np.random.default_rng(seed).random(shape)


# -- height maps ---------------------------------------------------------------------------
@pytest.mark.parametrize("bits", [8, 16])
def test_png_height_maps_are_normalised(tmp_path: Path, bits: int) -> None:
    img = random_image(bits)
    write_png(tmp_path / "h.png", img, bits)
    got = load_height_image(tmp_path / "h.png")
    assert got.shape == img.shape and got.dtype == np.float64
    levels = 2**bits - 1
    np.testing.assert_array_equal(got, np.round(img * levels) / levels)


def test_float_tiff_and_exr_are_read_as_stored(tmp_path: Path) -> None:
    import OpenEXR
    import tifffile

    img = (random_image(3) * 7.5 - 2.0).astype(np.float32)
    tifffile.imwrite(tmp_path / "h.tif", img[::-1])
    np.testing.assert_array_equal(load_height_image(tmp_path / "h.tif"), img)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"Y": np.ascontiguousarray(img[::-1])}) as f:
        f.write(str(tmp_path / "h.exr"))
    np.testing.assert_array_equal(load_height_image(tmp_path / "h.exr"), img)


def test_bad_image_files_name_the_field(tmp_path: Path) -> None:
    (tmp_path / "junk.png").write_bytes(b"not a png")
    spec = {"type": "texture", "image": str(tmp_path / "junk.png")}
    m, uv = torus_uv(8, 4)
    with pytest.raises(ValueError, match=r"displacement\.image: image file .*junk\.png"):
        db.Scene.from_trimesh(m, displacement=spec, uv=uv)
    with pytest.raises(ValueError, match=r"displacement\.image: no such image file"):
        db.Scene.from_trimesh(m, displacement={**spec, "image": "nope.png"}, uv=uv)
    rgb = np.zeros((4, 4, 3), np.uint8)
    rgb[..., 0] = 255
    Image.fromarray(rgb).save(tmp_path / "red.png")
    with pytest.raises(ValueError, match="must be greyscale"):
        load_height_image(tmp_path / "red.png")


# -- meshes from files ---------------------------------------------------------------------
def test_obj_with_seams_is_welded_and_keeps_face_varying_uv(tmp_path: Path) -> None:
    m, uv = torus_uv()
    write_soup_obj(tmp_path / "torus.obj", m, uv)
    sc = db.scene("mesh", path=str(tmp_path / "torus.obj"))
    assert sc.name == "torus"
    assert len(sc.vertices) == len(m.vertices) and sc.num_faces == len(m.faces)
    assert sc.uv.shape == (sc.num_faces, 3, 2)
    assert sc.meta["closed"] and "inside_point" in sc.meta
    assert sc.displacement == {"type": "constant", "value": 0.0}
    # Faces keep the file's order; each corner keeps its position and its own uv.
    np.testing.assert_allclose(sc.vertices[sc.faces], m.vertices[m.faces], atol=1e-6)
    np.testing.assert_allclose(sc.uv, uv, atol=1e-6)


def test_file_normals_are_kept_and_missing_ones_computed(tmp_path: Path) -> None:
    m = trimesh.creation.icosphere(1)
    tilted = m.vertex_normals + 0.3 * np.array([1.0, 0.0, 0.0])
    tilted /= np.linalg.norm(tilted, axis=1, keepdims=True)
    m.vertex_normals = tilted
    (tmp_path / "n.ply").write_bytes(m.export(file_type="ply", include_attributes=True))
    sc = db.scene("mesh", path=str(tmp_path / "n.ply"))
    np.testing.assert_allclose(sc.normals[sc.faces], tilted[m.faces], atol=1e-6)
    plain = trimesh.creation.icosphere(1)
    plain.export(tmp_path / "plain.stl")  # STL has no vertex normals
    sc = db.scene("mesh", path=str(tmp_path / "plain.stl"))
    assert len(sc.vertices) == 42  # STL repeats each corner: welded back
    assert (np.einsum("ij,ij->i", sc.normals, sc.vertices) > 0.98).all()
    # glTF: a multi-geometry file, concatenated.
    trimesh.Scene([trimesh.creation.icosphere(1),
                   trimesh.creation.box().apply_translation([3, 0, 0])]).export(
        tmp_path / "two.glb")
    assert db.scene("mesh", path=str(tmp_path / "two.glb")).num_faces == 80 + 12


def test_editing_the_file_gives_the_new_mesh(tmp_path: Path) -> None:
    path = tmp_path / "m.ply"
    trimesh.creation.icosphere(1).export(path)
    a = db.scene("mesh", path=str(path))
    a2 = db.scene("mesh", path=str(path))  # from the cache: the same scene
    assert a2.key == a.key
    trimesh.creation.icosphere(2).export(path)
    b = db.scene("mesh", path=str(path))
    assert b.num_faces == 320 and a.num_faces == 80 and b.key != a.key
    # A height map edited in place misses the cache too.
    ico = trimesh.creation.icosphere(1)
    ico.visual = trimesh.visual.TextureVisuals(uv=ico.vertices[:, :2] * 0.5 + 0.5)
    ico.export(tmp_path / "uv.obj")
    write_png(tmp_path / "h.png", np.zeros((4, 4)))
    spec = {"type": "texture", "image": str(tmp_path / "h.png"), "amplitude": 0.1}
    c = db.scene("mesh", path=str(tmp_path / "uv.obj"), displacement=spec)
    write_png(tmp_path / "h.png", np.ones((4, 4)))
    d = db.scene("mesh", path=str(tmp_path / "uv.obj"), displacement=spec)
    assert c.key != d.key
    assert np.all(c.h_hi < 0.01) and np.all(d.h_lo > 0.09)


def test_from_trimesh_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="mesh: expected a trimesh.Trimesh"):
        db.Scene.from_trimesh(np.zeros((3, 3)))
    m = trimesh.creation.icosphere(0)
    with pytest.raises(ValueError, match=r"uv: expected \(12, 2\) per vertex or \(20, 3, 2\)"):
        db.Scene.from_trimesh(m, uv=np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"path: mesh file .* cannot be read \(no such file\)"):
        db.scene("mesh", path="no/such/file.obj")


# -- the uv seam ---------------------------------------------------------------------------
def seam_scene(levels_seed: int | None = None) -> db.Scene:
    """The torus with a clamped random height map: across the u = 0 seam one side samples the
    image's left column and the other its right one, so their own heights differ."""
    m, uv = torus_uv()
    spec = {"type": "texture", "image": random_image(7), "amplitude": 0.08, "wrap": "clamp"}
    return db.Scene.from_trimesh(m, displacement=spec, uv=uv, name="seam-torus")


def test_seam_heights_differ_per_face_so_the_leak_test_bites() -> None:
    sc = seam_scene()
    # Faces sharing an edge on the u seam: same base point, different own uv.
    F = sc.faces
    gaps = []
    for f in range(sc.num_faces):
        for g in range(f + 1, sc.num_faces):
            shared = set(F[f].tolist()) & set(F[g].tolist())
            if len(shared) == 2 and not np.allclose(
                    [sc.uv[f, list(F[f]).index(v)] for v in shared],
                    [sc.uv[g, list(F[g]).index(v)] for v in shared]):
                va, vb = sorted(shared)
                bf = np.zeros(3)
                bg = np.zeros(3)
                bf[list(F[f]).index(va)] = bf[list(F[f]).index(vb)] = 0.5
                bg[list(F[g]).index(va)] = bg[list(F[g]).index(vb)] = 0.5
                h = sc.heights(np.array([f, g], np.int32), np.stack([bf, bg]))
                gaps.append(abs(h[0] - h[1]))
    assert len(gaps) >= 16  # the u seam (16 edges along v) and the v seam
    assert max(gaps) > 0.02  # the continuous per-face surface does crack there


@pytest.mark.parametrize("method", ["direct", "pretess"])
def test_uv_seam_does_not_leak(method: str, rng_seed: int) -> None:
    """2 x 10^4 rays from inside the seamed, displaced torus all hit, uniform and per-face N."""
    sc = seam_scene()
    rays = db.rays("inside", sc, count=20_000, seed=rng_seed)
    rng = np.random.default_rng(rng_seed)
    for N in (3, 8, rng.integers(1, 9, sc.num_faces).astype(np.int32)):
        m = db.method(method, N=N, threads=2)
        m.prepare(sc)
        hits = m.trace(rays)
        if method == "direct":
            assert_clean_walk(hits)
        assert hits.hit.all(), f"N={N}: {int((~hits.hit).sum())} rays leaked"


def test_tessellation_is_closed_across_the_seam() -> None:
    sc = seam_scene()
    t = db.tessellate(sc, 4)
    assert t.is_watertight
    # Closed in position too: no two distinct vertices share a position (a seam would
    # duplicate the edge's points with different heights instead).
    assert len(np.unique(np.round(t.vertices, 6), axis=0)) == len(t.vertices)


def test_grid_matches_brute_force_seam_rule() -> None:
    """brute.py implements the seam rule independently: the C++ grid points of every face
    (through the tessellator) are brute's, and brute's surface is closed on its own."""
    sc = seam_scene()
    N = 3
    tris, face_of, _ = micro_mesh(sc, N)
    t = db.tessellate(sc, N)
    base = t.face_attributes["base_face"]
    for f in range(sc.num_faces):
        ours = np.unique(t.vertices[t.faces[base == f]].reshape(-1, 3).round(5), axis=0)
        theirs = np.unique(tris[face_of == f].reshape(-1, 3).round(5), axis=0)
        np.testing.assert_allclose(ours, theirs, atol=2e-5, err_msg=f"face {f}")
    closed = trimesh.Trimesh(tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3))
    closed.merge_vertices(digits_vertex=9)
    assert closed.is_watertight


def test_pretess_agrees_with_brute_force_on_the_seam(rng_seed: int) -> None:
    sc = seam_scene()
    N = 3
    tris, face_of, _ = micro_mesh(sc, N)
    rng = np.random.default_rng(rng_seed)
    # Rays from outside aimed at points near the u seam (the half-plane y = 0, x > 0).
    n = 600
    phi = rng.uniform(0, 2 * np.pi, n)
    target = np.stack([R_MAJOR + R_MINOR * np.cos(phi), rng.normal(0, 0.05, n),
                       R_MINOR * np.sin(phi)], axis=1)
    o = target + np.stack([2.5 * np.cos(phi), rng.normal(0, 0.5, n), 2.5 * np.sin(phi)],
                          axis=1)
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_ref, idx = brute_force(tris, o, d)
    m = db.method("pretess", N=N, threads=2)
    m.prepare(sc)
    hits = m.trace(o, d)
    assert (idx >= 0).mean() > 0.9
    np.testing.assert_array_equal(hits.hit, idx >= 0)
    both = hits.hit
    # Embree is float32: t to about 1e-6 of the scene size.
    np.testing.assert_allclose(hits.t[both], t_ref[both], rtol=0, atol=2e-5 * sc.size)
    assert (hits.prim[both] == face_of[idx[both]]).mean() > 0.99


# -- the public API and the CLI on files -----------------------------------------------------
@pytest.fixture()
def model_files(tmp_path: Path) -> dict[str, Path]:
    m, uv = torus_uv()
    write_soup_obj(tmp_path / "torus.obj", m, uv)
    trimesh.creation.icosphere(2).export(tmp_path / "ball.ply")
    write_png(tmp_path / "h.png", random_image(11), bits=16)
    return {"obj": tmp_path / "torus.obj", "ply": tmp_path / "ball.ply",
            "png": tmp_path / "h.png", "dir": tmp_path}


def test_files_through_the_public_api(model_files: dict[str, Path]) -> None:
    spec = {"type": "texture", "image": str(model_files["png"]), "amplitude": 0.05}
    obj = db.scene("mesh", path=str(model_files["obj"]), displacement=spec)
    ply = db.scene("mesh", path=str(model_files["ply"]),
                   displacement={"type": "noise", "amplitude": 0.02, "frequency": 3.0})
    assert obj.name == "torus" and ply.name == "ball" and ply.uv is None
    for sc in (obj, ply):
        primary = db.rays("primary", sc, width=24, height=18)
        d = db.method("direct", N=6, threads=2)
        d.prepare(sc)
        hd = d.trace(primary)
        assert_clean_walk(hd)
        p = db.method("pretess", N=6, threads=2)
        p.prepare(sc)
        hp = p.trace(primary)
        assert 0.1 < hd.hit.mean() < 1.0
        assert (hd.hit == hp.hit).mean() > 0.99
        assert p.trace(db.rays("inside", sc, count=2000)).hit.all()
        shadow = db.rays("shadow", sc, points=hd.points(primary)[hd.hit],
                         normals=hd.normal[hd.hit])
        assert len(shadow) == int(hd.hit.sum())
        frame = hd.to_pandas(primary)
        assert len(frame) == len(primary) and frame["hit"].sum() == hd.hit.sum()
        assert {"t", "prim", "b", "c", "nx", "x", "cells"} <= set(frame.columns)
        assert frame.loc[~frame["hit"], "x"].isna().all()

        img = db.render(sc, "direct", 20, 16, N=4, spp=1, threads=2)
        assert img.shape == (16, 20, 3) and img.dtype == np.float64
        assert 0.0 <= img.min() and img.max() <= 1.0 and img.std() > 0.02

        t = db.tessellate(sc, 3)
        assert t.is_watertight and len(t.faces) == 9 * sc.num_faces
        base = t.face_attributes["base_face"]
        np.testing.assert_array_equal(np.bincount(base), np.full(sc.num_faces, 9))
        out = model_files["dir"] / f"{sc.name}-micro.ply"
        t.export(out)
        back = trimesh.load(out, process=False)
        assert len(back.faces) == len(t.faces)
        raw = back.metadata["_ply_raw"]["face"]["data"]
        np.testing.assert_array_equal(raw["base_face"], base)
        t.export(model_files["dir"] / f"{sc.name}-micro.obj")
        assert len(trimesh.load(model_files["dir"] / f"{sc.name}-micro.obj").faces) == len(t.faces)


def test_render_overrides_camera_and_light(model_files: dict[str, Path]) -> None:
    sc = db.scene("mesh", path=str(model_files["ply"]))
    base = db.render(sc, "direct", 12, 12, N=2, spp=1, cache=False)
    cam = dict(sc.meta["camera"], eye=[0.0, 0.0, 4.0], target=[0.0, 0.0, 0.0])
    moved = db.render(sc, "direct", 12, 12, camera=cam, light=[0.0, 0.0, -5.0], N=2, spp=1,
                      cache=False)
    assert not np.allclose(base, moved)
    with pytest.raises(ValueError, match="light: expected a finite point"):
        db.render(sc, "direct", 8, 8, light=[1.0, 2.0], N=2)


def test_files_through_the_cli(model_files: dict[str, Path],
                               capsys: pytest.CaptureFixture[str]) -> None:
    obj, ply, png = (str(model_files[k]) for k in ("obj", "ply", "png"))
    out = model_files["dir"] / "hits.npz"
    assert main(["trace", "--mesh", obj, "--height", png, "--amplitude", "0.05", "--N", "4",
                 "--size", "16x12", "--threads", "1", "--out", str(out)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["scene"] == "torus" and s["rays"] == 192 and 0 < s["hit_fraction"] < 1
    assert np.load(out)["t"].shape == (192,)
    img = model_files["dir"] / "ball.png"
    assert main(["render", "--mesh", ply, "--N", "3", "--size", "16x12", "--spp", "1",
                 "--threads", "1", "--out", str(img)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["scene"] == "ball" and info["micro_triangles"] == 9 * 320
    assert np.asarray(Image.open(img)).shape[:2] == (12, 16)
    # A height map needs a mesh with uv; the PLY has none.
    assert main(["render", "--mesh", ply, "--height", png, "--out", str(img)]) == 2
    assert "uv" in capsys.readouterr().err


def test_every_option_has_help_with_its_default(capsys: pytest.CaptureFixture[str]) -> None:
    from dispbench.harness.cli import build_parser

    p = build_parser()
    sub = next(a for a in p._actions if a.choices and "render" in a.choices)
    for name, sp in sub.choices.items():
        for a in sp._actions:
            if a.option_strings and a.dest != "help":
                assert a.help, f"{name} {a.option_strings[0]} has no help"
        text = sp.format_help()
        for a in sp._actions:
            if a.option_strings and a.default not in (None, False, [], "==SUPPRESS=="):
                assert "default" in (a.help or "") or f"(default: {a.default})" in " ".join(
                    text.split()), f"{name} {a.option_strings[0]}: default not shown"
    top = p.format_help()
    assert "``" not in top
    assert main(["list"]) == 0
    listing = capsys.readouterr().out
    assert "path=None, displacement=None" in listing and "subdivisions=0, radius=1.0" in listing


README = Path(__file__).resolve().parent.parent / "README.md"
BENCH_DOC = README.parent / "docs" / "benchmarks.md"


@pytest.mark.skipif(not BENCH_DOC.exists(), reason="README.md and docs/ are not beside the tests")
def test_readme_your_own_model_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's "Your own model" code and the suite example of docs/benchmarks.md run as
    written."""
    import re

    from dispbench.harness.suite import load_suite

    text = README.read_text() + BENCH_DOC.read_text()
    code = next(b for b in re.findall(r"```python\n(.*?)```", text, re.S) if '"mesh"' in b)
    toml = next(b for b in re.findall(r"```toml\n(.*?)```", text, re.S) if '"mesh"' in b)
    monkeypatch.chdir(tmp_path)
    m, uv = torus_uv()
    write_soup_obj(tmp_path / "model.obj", m, uv)
    write_png(tmp_path / "heights.png", random_image(5))
    exec(compile(code.replace("N=16", "N=2").replace("320", "32").replace("240", "24"),
                 "README", "exec"), {})
    assert (tmp_path / "model.png").is_file() and (tmp_path / "model-micro.ply").is_file()
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "model.obj").write_bytes((tmp_path / "model.obj").read_bytes())
    (tmp_path / "models" / "heights.png").write_bytes((tmp_path / "heights.png").read_bytes())
    (tmp_path / "my_model.toml").write_text(toml)
    suite = load_suite(str(tmp_path / "my_model.toml"))
    assert len(suite.jobs) == 2 * 3 * 2
    job = suite.jobs[0]
    assert job.scene.name == "mesh" and job.scene.params["path"] == "models/model.obj"
    sc = db.scene("mesh", **job.scene.params)
    assert sc.name == "model" and sc.displacement["type"] == "texture"
