"""Method.update: after an edit of the displacement (amplitude, texture rectangle, noise seed),
every registered method traces bitwise what a fresh prepare on the edited scene traces, and a
stale ``faces`` (an edit outside the faces named) is refused. Scene.faces_touched_by is checked
against sampled heights (an independent oracle: a sample can only show a face it missed)."""

from __future__ import annotations

import numpy as np
import pytest

import dispbench as db
from dispbench.datasets import Rays, Scene
from dispbench.datasets.edits import edit_texture
from dispbench.datasets.scenes.texture_plane import texture_plane
from dispbench.harness.testing import _same_hits
from dispbench.methods import registry

SEED = 25


def _plane(amplitude: float = 0.06) -> Scene:
    return texture_plane(cells=4, tiles=1, texels=16, amplitude=amplitude, seed=3)


def _with(scene: Scene, displacement: dict) -> Scene:
    return Scene(scene.vertices, scene.faces, scene.normals, displacement=displacement,
                 uv=scene.uv, name=scene.name + "-edited")


def _noise_sphere(seed: int, amplitude: float = 0.03) -> Scene:
    ico = db.scene("icosphere", subdivisions=1)
    spec = {"type": "sum", "terms": [
        {"type": "sphere", "radius": 1.0},
        {"type": "noise", "amplitude": amplitude, "frequency": 3.0, "octaves": 2,
         "seed": seed}]}
    return Scene(ico.vertices, ico.faces, ico.normals, displacement=spec, name=f"noise-{seed}")


def _plane_rays(n: int = 500) -> Rays:
    rng = np.random.default_rng(SEED)
    o = np.column_stack([rng.uniform(-0.1, 1.1, n), rng.uniform(-0.1, 1.1, n), np.full(n, 1.0)])
    d = np.column_stack([rng.normal(0, 0.2, n), rng.normal(0, 0.2, n), -np.ones(n)])
    return Rays.make(o, d)


def _sphere_rays(n: int = 500) -> Rays:
    rng = np.random.default_rng(SEED)
    o = rng.normal(size=(n, 3))
    o = 2.5 * o / np.linalg.norm(o, axis=1, keepdims=True)
    return Rays.make(o, rng.normal(size=(n, 3)) * 0.7 - o)


def _bumped(block: np.ndarray) -> np.ndarray:
    return block + 0.7 * np.cos(np.arange(block.size).reshape(block.shape))


RECT = (0.3, 0.55, 0.55, 0.8)  # a quarter by a quarter of the image


def _edits() -> dict[str, tuple[Scene, Scene, np.ndarray | None, Rays]]:
    """name -> (scene A, scene B, the faces to name, rays)."""
    a = _plane()
    tex_b = _with(a, edit_texture(a.displacement, RECT, _bumped))
    return {
        "amplitude": (a, _plane(amplitude=0.09), None, _plane_rays()),
        "texture-rect": (a, tex_b, a.faces_touched_by(RECT), _plane_rays()),
        "noise-seed": (_noise_sphere(1), _noise_sphere(2), None, _sphere_rays()),
    }


EDITS = _edits()


def _method_names() -> list[str]:
    return [n for n in registry.names() if not registry.unavailable_reason(n)]


def _make(name: str) -> db.Method:
    cls = registry.get(name)
    return cls(**{**dict(cls.smoke_params), "threads": 1})


@pytest.mark.parametrize("edit", sorted(EDITS))
@pytest.mark.parametrize("name", _method_names())
def test_update_equals_fresh_prepare(name: str, edit: str) -> None:
    a, b, faces, rays = EDITS[edit]
    m = _make(name)
    m.prepare(a)
    before = m.trace(rays)
    stats = m.update(b, faces)
    assert isinstance(stats, db.BuildStats)
    assert m.scene is b
    got = m.trace(rays)
    fresh = _make(name)
    fresh.prepare(b)
    want = fresh.trace(rays)
    why = _same_hits(got, want, counters=False)
    assert why is None, f"{name} after update ({edit}): {why}"
    # Not vacuous: the edit changes what is traced.
    assert _same_hits(before, want, counters=False) is not None
    if name in {"direct", "march", "hier", "hierstore"}:  # exact accounts, no trace history
        assert m.memory_bytes() == fresh.memory_bytes()


@pytest.mark.parametrize("name", _method_names())
def test_stale_faces_refused(name: str) -> None:
    a, b, faces, rays = EDITS["texture-rect"]
    m = _make(name)
    m.prepare(a)
    before = m.trace(rays)
    changed = a.changed_faces(b)
    assert changed.size and np.isin(changed, faces).all()
    victim = int(changed[len(changed) // 2])
    with pytest.raises(ValueError, match=f"face {victim}'s displacement changed"):
        m.update(b, np.setdiff1d(faces, [victim]))
    with pytest.raises(ValueError, match="face 0's displacement changed"):
        m.update(EDITS["amplitude"][1], [])
    # Refused, so still the prepared scene, bitwise.
    assert m.scene is a
    assert _same_hits(m.trace(rays), before, counters=False) is None


def test_update_refuses_another_mesh_and_bad_faces() -> None:
    a = _plane()
    m = db.method("direct", N=4, threads=1)
    with pytest.raises(RuntimeError, match="prepare"):
        m.update(a)
    m.prepare(a)
    other = texture_plane(cells=5, tiles=1, texels=16, seed=3)
    with pytest.raises(ValueError, match="base mesh"):
        m.update(other)
    with pytest.raises(ValueError, match=r"faces\[1\]"):
        m.update(a, [0, a.num_faces])
    with pytest.raises(ValueError, match="Scene"):
        m.update("scene")  # type: ignore[arg-type]


def _sampled_changes(a: Scene, b: Scene, per_face: int = 64) -> np.ndarray:
    """Faces where sampled heights differ (corners, edges and random interior points)."""
    rng = np.random.default_rng(SEED)
    F = a.num_faces
    w = rng.dirichlet(np.ones(3), size=per_face)
    w = np.vstack([np.eye(3), [[0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5]], w])
    fid = np.repeat(np.arange(F, dtype=np.int32), len(w))
    bary = np.tile(w, (F, 1))
    diff = a.heights(fid, bary) != b.heights(fid, bary)
    return np.unique(fid[diff])


@pytest.mark.parametrize("rect", [(0.3, 0.55, 0.55, 0.8), (0.0, 0.0, 0.07, 1.0),
                                  (0.93, 0.93, 1.0, 1.0), (0.0, 0.0, 1.0, 1.0)])
@pytest.mark.parametrize("tiles,wrap", [(1, "repeat"), (2.5, "repeat"), (1, "clamp")])
def test_faces_touched_by_covers_sampled_changes(rect, tiles, wrap) -> None:
    base = texture_plane(cells=6, tiles=tiles, texels=16, seed=4)
    a = _with(base, {**base.displacement, "wrap": wrap})
    b = _with(a, edit_texture(a.displacement, rect, _bumped))
    touched = a.faces_touched_by(rect)
    changed = _sampled_changes(a, b)
    assert changed.size, "the edit must change some sampled height"
    assert np.isin(changed, touched).all(), np.setdiff1d(changed, touched)
    assert np.isin(changed, a.changed_faces(b)).all()
    if rect != (0.0, 0.0, 1.0, 1.0) and tiles == 1:
        assert touched.size < a.num_faces  # conservative, but not everything


def test_faces_touched_by_follows_seams() -> None:
    """Face-varying uv: a face whose corners map far from the edit can still read the edited
    texels through a neighbour's uv on their shared edge (grid.hpp's seam rule)."""
    base = texture_plane(cells=4, tiles=1, texels=16, seed=4)
    cuv = base.corner_uv().copy()
    cuv[1::2] = 1.0 - cuv[1::2]  # every odd face sees the image mirrored: seams everywhere
    spec = base.displacement
    a = Scene(base.vertices, base.faces, base.normals, displacement=spec, uv=cuv, name="seams")
    rect = (0.05, 0.05, 0.3, 0.3)
    b = Scene(a.vertices, a.faces, a.normals, displacement=edit_texture(spec, rect, _bumped),
              uv=cuv, name="seams-edited")
    changed = _sampled_changes(a, b)
    assert changed.size
    assert np.isin(changed, a.faces_touched_by(rect)).all()


def test_changed_faces_kinds() -> None:
    a = _plane()
    F = a.num_faces
    assert a.changed_faces(_with(a, a.displacement)).size == 0
    assert a.changed_faces(_plane(amplitude=0.07)).size == F
    n1, n2 = EDITS["noise-seed"][:2]
    assert n1.changed_faces(n2).size == n1.num_faces
    tiny = _with(a, edit_texture(a.displacement, (0.5, 0.5, 0.5, 0.5), lambda x: x))
    assert a.changed_faces(tiny).size == 0  # no texel centre inside a point-sized rect
    with pytest.raises(ValueError, match="uv_rect"):
        a.faces_touched_by((0.5, 0.5, 0.4, 0.6))
    with pytest.raises(ValueError, match="no texture"):
        n1.faces_touched_by((0, 0, 1, 1))


@pytest.mark.parametrize("name", ["direct", "march", "hier", "hierstore", "cache"])
def test_tracer_update_rebuilds_only_the_named_faces(name: str) -> None:
    """The C++ update is partial: told that no face changed (bypassing Method.update's check),
    hier's and hierstore's trees keep the old heights, and their hits differ from a fresh
    build's on the edited scene, which is why the check refuses a stale ``faces`` (direct,
    march and cache evaluate heights from the new program, so only their shells go stale, and
    on these rays that does not show). Told every face, each matches the fresh build bitwise."""
    a, b, faces, rays = EDITS["texture-rect"]
    m = _make(name)
    m.prepare(a)
    fresh = _make(name)
    fresh.prepare(b)
    want = fresh.trace(rays)
    m._tracer.update(b.core, np.zeros(0, np.int32), 1)
    if name in {"hier", "hierstore"}:
        assert _same_hits(m.trace(rays), want, counters=False) is not None
    m._tracer.update(b.core, np.arange(a.num_faces, dtype=np.int32), 1)
    assert _same_hits(m.trace(rays), want, counters=False) is None
    with pytest.raises(ValueError, match="sorted distinct"):
        m._tracer.update(b.core, np.array([3, 2], np.int32), 1)


def _seam_scenes() -> tuple[Scene, Scene, tuple[float, float, float, float]]:
    base = texture_plane(cells=4, tiles=1, texels=16, seed=4)
    cuv = base.corner_uv().copy()
    cuv[1::2] = 1.0 - cuv[1::2]
    a = Scene(base.vertices, base.faces, base.normals, displacement=base.displacement, uv=cuv,
              name="seams")
    rect = (0.05, 0.05, 0.3, 0.3)
    return a, _with(a, edit_texture(a.displacement, rect, _bumped)), rect


@pytest.mark.parametrize("edit", [*sorted(EDITS), "seams"])
def test_scene_edited_is_the_fresh_scene(edit: str) -> None:
    """Scene.edited reuses the unchanged faces' bounds: bitwise a fresh Scene's bounds and
    key, and the methods cannot tell them apart (update checks the bounds too)."""
    if edit == "seams":
        a, b, _ = _seam_scenes()
    else:
        a, b, _, _ = EDITS[edit]
    e = a.edited(b.displacement, name=b.name)
    b = Scene(a.vertices, a.faces, a.normals, displacement=b.displacement, uv=a.uv,
              name=b.name, meta=a.meta)  # edited keeps the meta
    assert np.array_equal(e.h_lo, b.h_lo) and np.array_equal(e.h_hi, b.h_hi)
    assert e.key == b.key
    assert a.changed_faces(e).tolist() == a.changed_faces(b).tolist()
    other = texture_plane(cells=5, tiles=1, texels=16, seed=3)
    with pytest.raises(ValueError, match="base mesh"):
        Scene(other.vertices, other.faces, other.normals, displacement=other.displacement,
              uv=other.uv, bounds_from=a)


def test_the_edit_tool_reports_bitwise_updates() -> None:
    """harness/tools/edit.py on a tiny case: one row per method and edit, every update
    bitwise the fresh build (its ``same`` column), texture edits naming fewer faces."""
    from dispbench.harness.tools.edit import Case, measure, report

    cases = (Case("mesh", {}, 2, ("primary", {"width": 12, "height": 12}),
                  ("direct", "hier", "cache"), texture=True, texels=16),)
    rows = measure(cases, threads=1, log=lambda s: None)
    assert {r["edit"] for r in rows} == {"amplitude", "texture 1%", "texture 10%",
                                         "texture 100%"}
    assert len(rows) == 4 * 3 and all(r["same"] is True for r in rows)
    small = [r for r in rows if r["edit"] == "texture 1%"]
    assert all(r["faces"] < r["faces"] / r["faces_share"] for r in small)
    assert "| mesh+texture |" in report(rows, 1, False)


def test_the_edit_tool_takes_the_scenes_own_levels() -> None:
    """The paper suite's terrain case: N = "per-face" reads the scene's meta["N_per_face"] (a
    full-table run once stopped at that case with a KeyError)."""
    from dispbench.harness.tools.edit import FULL, Case, measure

    assert {c.N for c in FULL if c.scene == "terrain"} == {"per-face"}
    cases = (Case("terrain", {"cells": 4}, "per-face", ("primary", {"width": 8, "height": 6}),
                  ("direct",)),)
    rows = measure(cases, threads=1, log=lambda s: None)
    assert rows and all(r["N"] == "per-face" and r["same"] is True for r in rows)


@pytest.mark.parametrize("name", ["direct", "hier", "hierstore", "march"])
@pytest.mark.parametrize("scale", [1e-60, 1e60])
@pytest.mark.parametrize("radius", [1.0, 3.0])
def test_update_far_from_unit_size(name: str, scale: float, radius: float) -> None:
    """Scenes far from unit size are traced in a power-of-two frame (tracer_binding.hpp): an
    edit at 1e+-60 gives a fresh prepare's hits bitwise, whether the frame stays (an
    amplitude edit) or moves (the sphere's radius 1 -> 3 triples the shell's reach: the
    tracer is then prepared again, and says so by not reporting updated faces)."""
    ico = db.scene("icosphere", subdivisions=1)

    def scene(r: float, amplitude: float) -> Scene:
        spec = {"type": "sum", "terms": [
            {"type": "sphere", "radius": r * scale},
            {"type": "scale", "factor": scale, "of": {
                "type": "noise", "amplitude": amplitude, "frequency": 3.0 / scale,
                "octaves": 2}}]}
        return Scene(ico.vertices * scale, ico.faces, ico.normals, displacement=spec,
                     name="far")

    a, b = scene(1.0, 0.03), scene(radius, 0.1)
    rays = _sphere_rays(300)
    rays = Rays.make(rays.origins * scale * 1.5, rays.directions)
    m = _make(name)
    m.prepare(a)
    stats = m.update(b)
    assert ("updated_faces" in stats.extra) == (radius == 1.0), stats.extra
    fresh = _make(name)
    fresh.prepare(b)
    got, want = m.trace(rays), fresh.trace(rays)
    assert want.hit.mean() > 0.1
    why = _same_hits(got, want, counters=False)
    assert why is None, f"{name} after update at scale {scale}: {why}"
