"""The command line: outputs whole or absent (atomic, umask modes, no file after a failed
write), file-system errors as one line, --plugin on every subcommand that takes a method,
``trace``'s timings and counters, ``render``'s camera options, and no import loops."""

from __future__ import annotations

import ast
import errno
import json
import os
from pathlib import Path

import numpy as np
import pytest

import dispbench as db
from dispbench.datasets import atomic
from dispbench.harness.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    try:
        rc = main(list(argv))
    except SystemExit as e:  # argparse errors
        rc = int(e.code)
    out, err = capsys.readouterr()
    return rc, out, err


# -- whole or absent ----------------------------------------------------------------------
@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_file_mode_follows_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        atomic.write_text_atomic(tmp_path / "runs.csv", "a,b\n")
        atomic.write_npz_atomic(tmp_path / "h.npz", t=np.zeros(3))
    finally:
        os.umask(old)
    for name in ("runs.csv", "h.npz"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~umask, name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.npz", "runs.csv"]


class _FullDisk:
    """A file that takes ``room`` bytes, then fails as a full disk does (ENOSPC)."""

    def __init__(self, f, room: int) -> None:
        self.f, self.room = f, room

    def write(self, b) -> int:
        b = bytes(b)
        if len(b) > self.room:
            self.f.write(b[:self.room])
            self.room = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(b)
        return self.f.write(b)

    def __getattr__(self, name):
        return getattr(self.f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.f.close()


def _full_disk(monkeypatch, room: int = 100) -> None:
    real = os.fdopen
    monkeypatch.setattr(atomic.os, "fdopen", lambda fd, mode: _FullDisk(real(fd, mode), room))


def test_failed_write_leaves_no_file_and_keeps_the_old_one(tmp_path, monkeypatch):
    p = tmp_path / "h.npz"
    _full_disk(monkeypatch)
    with pytest.raises(OSError, match="No space left") as e:
        atomic.write_npz_atomic(p, t=np.zeros(10_000))
    assert e.value.filename == str(p)  # the error names the file being written
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    p.write_bytes(b"old")
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (_ for _ in ()).throw(
        OSError(errno.ENOSPC, "No space left on device")))
    with pytest.raises(OSError):
        atomic.write_text_atomic(p, "new")
    assert p.read_bytes() == b"old" and [x.name for x in tmp_path.iterdir()] == ["h.npz"]


def test_trace_out_on_a_full_disk_leaves_no_archive(tmp_path, monkeypatch, capsys):
    _full_disk(monkeypatch)
    out = tmp_path / "h.npz"
    rc, _, err = run(capsys, "trace", "--N", "2", "--size", "32x32", "--out", str(out))
    assert rc == 1
    assert err.strip().splitlines() == [f"dispbench: error: '{out}': No space left on device"]
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux's /dev/full")
def test_a_real_full_device_is_one_line_and_stays_a_device(capsys):
    # /dev/full fails every write with ENOSPC: a real full disk, without root tricks. The
    # writer writes devices in place (it must never rename a file over one).
    rc, _, err = run(capsys, "trace", "--N", "2", "--size", "64x64", "--out", "/dev/full")
    assert rc == 1
    assert err.strip().splitlines() == ["dispbench: error: '/dev/full': No space left on device"]
    assert Path("/dev/full").is_char_device()


def test_unwritable_folder_is_one_line_and_debug_shows_the_traceback(tmp_path, monkeypatch,
                                                                     capsys):
    blocker = tmp_path / "results"
    blocker.write_text("a file where the folder should be")
    rc, _, err = run(capsys, "trace", "--N", "2", "--size", "4x4", "--out",
                     str(blocker / "h.npz"))
    assert rc == 1 and "Traceback" not in err
    assert err.strip().splitlines() == [f"dispbench: error: '{blocker}': Not a directory"] or \
        err.strip().splitlines() == [f"dispbench: error: '{blocker}': a file is in the way of "
                                     "the folder"]
    # A read-only folder: tests run as root, where chmod does not stop writes, so the
    # refusal the kernel would give is injected where the file is created.
    ro = tmp_path / "ro"
    ro.mkdir()

    def refuse(path, *a, **k):
        if Path(path).parent == ro:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, *a, **k)

    real_open = os.open
    monkeypatch.setattr(atomic.os, "open", refuse)
    rc, _, err = run(capsys, "trace", "--N", "2", "--size", "4x4", "--out", str(ro / "h.npz"))
    assert rc == 1 and "Traceback" not in err
    line, = err.strip().splitlines()
    assert line.startswith(f"dispbench: error: '{ro}") and line.endswith("Permission denied")
    assert list(ro.iterdir()) == []
    rc, _, err = run(capsys, "--debug", "trace", "--N", "2", "--size", "4x4", "--out",
                     str(ro / "h.npz"))
    assert rc == 1 and "Traceback (most recent call last)" in err and "PermissionError" in err


def test_missing_plugin_file_is_one_line(capsys, tmp_path):
    missing = tmp_path / "nope.py"
    for cmd in ("list", "trace", "render", "leaks", "figures"):
        rc, _, err = run(capsys, cmd, "--plugin", str(missing))
        assert rc == 2, cmd
        assert err.strip().splitlines() == [f"dispbench: error: --plugin '{missing}': no such "
                                            "file"], cmd


# -- --plugin everywhere, trace's report --------------------------------------------------
@pytest.mark.parametrize("cmd", ["list", "trace", "render", "bench", "figures", "leaks"])
def test_every_method_subcommand_takes_plugin(cmd):
    args = build_parser().parse_args([cmd, "--plugin", "a.py", "--plugin", "b"])
    assert args.plugin == ["a.py", "b"]


PLUGIN_SRC = """
import dispbench as db
from dispbench.methods.direct.method import Direct


@db.register
class {cls}(Direct):
    name = "{name}"
    description = "test plug-in: direct under another name"
"""


def test_plugin_methods_are_known_to_list_trace_and_render(tmp_path, capsys, monkeypatch):
    from dispbench.methods import registry

    monkeypatch.setenv("DISPBENCH_CACHE", str(tmp_path / "cache"))
    for i, cmd in enumerate(("list", "trace", "render")):
        name = f"cliplugin{i}"
        plugin = tmp_path / f"{name}.py"
        plugin.write_text(PLUGIN_SRC.format(cls=name.title(), name=name))
        assert name not in registry.names()
        try:
            argv = {"list": ["list"],
                    "trace": ["trace", "--method", name, "--N", "2", "--size", "8x8"],
                    "render": ["render", "--method", name, "--N", "2", "--size", "8x8",
                               "--spp", "1", "--mode", "normals", "--out",
                               str(tmp_path / "r.png")]}[cmd]
            rc, out, err = run(capsys, *argv, "--plugin", str(plugin))
            assert rc == 0, err
            assert name in out, out
        finally:
            if name in registry.names():
                registry.unregister(name)


def test_trace_prints_timings_and_writes_counters(tmp_path, capsys):
    out = tmp_path / "h.npz"
    rc, text, err = run(capsys, "trace", "--N", "4", "--threads", "1", "--size", "16x12",
                        "--out", str(out))
    assert rc == 0, err
    s = json.loads(text)
    assert s["rays"] == 16 * 12
    assert s["build_s"] >= 0 and s["trace_s"] > 0
    assert s["mrays_per_s"] == pytest.approx(s["rays"] / s["trace_s"] / 1e6, rel=0.01, abs=1e-3)
    m = db.method("direct", N=4, threads=1)
    sc = db.scene("icosphere")
    m.prepare(sc)
    h = m.trace(db.Camera(**sc.meta["camera"]).rays(16, 12))
    with np.load(out) as z:
        np.testing.assert_array_equal(z["t"], h.t)
        np.testing.assert_array_equal(z["prim"], h.prim)
        assert sorted(k for k in z.files if k.startswith("counter_")) == \
            sorted(f"counter_{k}" for k in h.counters)
        for k, v in h.counters.items():
            np.testing.assert_array_equal(z[f"counter_{k}"], v)


def test_scene_parameter_errors_name_the_parameter(capsys):
    rc, _, err = run(capsys, "trace", "--scene-param", "wobble=1", "--size", "4x4")
    assert rc == 2 and "unknown parameter(s) ['wobble']; known: subdivisions, radius" in err
    for val, msg in (("nan", "radius: must be a number, got 'nan'"),
                     ("NaN", "radius: must be finite, got nan"),
                     ("{bad", "radius: must be a number, got '{bad'"),
                     ("-1", "radius: must be a number in (0, 1e+100], got -1")):
        rc, _, err = run(capsys, "trace", "--scene-param", f"radius={val}", "--size", "4x4")
        assert rc == 2 and "Traceback" not in err
        assert err.strip() == f"dispbench: error: scene 'icosphere': {msg}", err


# -- render's camera ----------------------------------------------------------------------
def test_render_camera_options(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("DISPBENCH_CACHE", str(tmp_path / "cache"))
    png = tmp_path / "r.png"
    rc, out, err = run(capsys, "render", "--N", "2", "--size", "12x8", "--spp", "1",
                       "--mode", "normals", "--out", str(png), "--eye", "0,-4,0",
                       "--target", "0,0,0.5", "--up", "0,0,2", "--fov", "30")
    assert rc == 0, err
    cam = json.loads(out)["camera"]
    assert cam == {"eye": [0.0, -4.0, 0.0], "target": [0.0, 0.0, 0.5], "up": [0.0, 0.0, 2.0],
                   "fov_deg": 30.0}
    assert png.stat().st_size > 0
    # --eye alone: auto-framing. It looks at the bounding-sphere centre with the scene
    # camera's up, and the field of view just fits the sphere (the narrower, horizontal
    # side of a portrait image).
    from dispbench.datasets.raysets import bounding_sphere

    centre, r = bounding_sphere(db.scene("icosphere"))
    own = db.scene("icosphere").meta["camera"]
    for size, aspect in (("8x8", 1.0), ("6x12", 0.5), ("12x6", 1.0)):
        rc, out, err = run(capsys, "render", "--N", "2", "--size", size, "--spp", "1",
                           "--mode", "normals", "--out", str(png), "--eye", "3,1,2")
        assert rc == 0, err
        cam = json.loads(out)["camera"]
        assert cam["eye"] == [3.0, 1.0, 2.0] and np.allclose(cam["target"], centre, atol=1e-12)
        assert cam["up"] == list(own["up"])
        half_v = np.radians(cam["fov_deg"]) / 2
        half_narrow = np.arctan(np.tan(half_v) * aspect)
        assert np.sin(half_narrow) * np.linalg.norm(np.subtract([3, 1, 2], centre)) == \
            pytest.approx(r, rel=1e-9), size
    # ... and a given --fov is kept.
    rc, out, err = run(capsys, "render", "--N", "2", "--size", "8x8", "--spp", "1",
                       "--mode", "normals", "--out", str(png), "--eye", "3,1,2", "--fov", "25")
    assert rc == 0 and json.loads(out)["camera"]["fov_deg"] == 25.0, err
    for argv, msg in ((("--eye", "1,2"), "--eye: expected X,Y,Z"),
                      (("--fov", "200"), "camera.fov_deg: must be in (0, 180)"),
                      (("--eye", "0,0,3", "--target", "0,0,0"), "camera.up: [0.0, 0.0, 1.0] is "
                       "parallel to the view direction")):
        rc, _, err = run(capsys, "render", "--size", "4x4", "--out", str(png), *argv)
        assert rc == 2 and msg in err, err


def test_camera_default_up_agrees_with_the_scenes():
    assert db.Camera((0, -3, 0), (0, 0, 0)).up == (0.0, 0.0, 1.0)
    for name in ("icosphere", "icosphere-smooth", "bumpy", "pottery", "texture-plane"):
        assert tuple(db.scene(name).meta["camera"]["up"]) == db.Camera.__dataclass_fields__[
            "up"].default, name
    assert tuple(db.scene("mesh").meta["camera"]["up"]) == (0.0, 1.0, 0.0)  # mesh files: y up


def test_mesh_auto_framing_fits_the_bounding_sphere():
    sc = db.scene("mesh")  # the shipped torus
    cam = db.Camera(**sc.meta["camera"])
    eye, tgt = np.asarray(cam.eye), np.asarray(cam.target)
    fwd = (tgt - eye) / np.linalg.norm(tgt - eye)
    right = np.cross(fwd, cam.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    half = np.tan(np.radians(cam.fov_deg) / 2)
    reach = max(np.abs(sc.h_lo).max(), np.abs(sc.h_hi).max())
    # Every shell corner, in image-plane coordinates, inside the square view.
    for s in (-reach, reach):
        p = sc.vertices + s * sc.normals - eye
        z = p @ fwd
        assert (z > 0).all()
        assert np.abs(p @ right / z).max() < half and np.abs(p @ up / z).max() < half
    # ... and tight: the bounding sphere touches the view cone (within 1 %).
    centre = 0.5 * (sc.vertices.min(0) + sc.vertices.max(0))
    r = np.linalg.norm(sc.vertices - centre, axis=1).max() + reach
    assert np.linalg.norm(eye - centre) == pytest.approx(r / np.sin(np.radians(cam.fov_deg) / 2),
                                                         rel=1e-9)


# -- no import loops ----------------------------------------------------------------------
def _imports(path: Path) -> set[str]:
    """Every module a file imports (relative ones resolved to dotted names under the root)."""
    pkg = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1] if node.level else []
            mod = ".".join([*base, *(node.module.split(".") if node.module else [])])
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


@pytest.mark.skipif(not (ROOT / "harness").is_dir(),
                    reason="reads the source tree, which is beside the tests in the repository "
                           "only (not in the wheel run from outside the checkout)")
def test_no_import_loops_between_cli_modules_and_scene_and_mesh_io():
    assert not {"harness.cli"} & _imports(ROOT / "harness" / "render_cli.py")
    assert not {"harness.render_cli"} & _imports(ROOT / "harness" / "cli.py")
    mesh_io = _imports(ROOT / "datasets" / "mesh_io.py")
    assert not {m for m in mesh_io if m == "datasets.scene" or m.startswith("datasets.scenes")}
