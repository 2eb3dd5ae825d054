"""The scripts in examples/ run as written (each in a fresh folder, as a user would)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh
from PIL import Image

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
pytestmark = pytest.mark.skipif(not EXAMPLES.is_dir(),
                                reason="examples/ is in the repository, not in the wheel")


def run(tmp_path: Path, script: str, *args: str) -> str:
    env = {**os.environ, "DISPBENCH_CACHE": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, str(EXAMPLES / script), *args], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_own_mesh_image(tmp_path: Path) -> None:
    out = run(tmp_path, "own_mesh_image.py")
    assert "torus: 2304 faces" in out
    img = np.asarray(Image.open(tmp_path / "own_mesh.png"))
    assert img.shape[:2] == (180, 240) and img.std() > 10
    # A user's own files work the same way.
    run(tmp_path, "own_mesh_image.py", "torus.obj", "ripples.png", "--out", "again.png")
    assert (tmp_path / "again.png").is_file()


def test_compare_methods(tmp_path: Path) -> None:
    out = run(tmp_path, "compare_methods.py", "--N", "4")
    table = pd.read_csv(tmp_path / "compare.csv")
    assert set(table.method) == {"direct", "pretess", "march"}
    assert len(table) == 3 * 64 * 48 and "pretess" in out
    by = table.pivot(index="ray", columns="method", values="hit")
    assert (by.direct == by.pretess).mean() > 0.99 and by.direct.mean() > 0.1


def test_export_micro_surface(tmp_path: Path) -> None:
    out = run(tmp_path, "export_micro_surface.py", "--N", "4")
    assert "closed: True" in out
    micro = trimesh.load(tmp_path / "micro.ply", process=False)
    assert len(micro.faces) == 80 * 16 and micro.is_watertight
    base = micro.metadata["_ply_raw"]["face"]["data"]["base_face"]
    np.testing.assert_array_equal(np.bincount(base), np.full(80, 16))
