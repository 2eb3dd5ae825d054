"""``mesh``: your own triangle mesh from a file, optionally displaced."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..scene import Scene
from ..validation import FilePath, OrNone, Table, checked_params

DEMO = Path(__file__).parent / "data" / "torus.obj"


@checked_params("scene 'mesh'", path=OrNone(FilePath()), displacement=OrNone(Table()))
def mesh(path: str | None = None, displacement: dict[str, Any] | None = None) -> Scene:
    """Your mesh file (OBJ, PLY, STL, glTF, ... as trimesh reads it), optionally displaced.

    Welded by position, with the file's uv; no displacement unless ``displacement`` (a spec
    dict; a texture's ``image`` may be a PNG/TIFF/EXR path). Without ``path``, a shipped demo:
    a 256-face torus whose OBJ uv has seams (``data/torus.obj``).

    Named after the file. Cached by the file's content (and the image's), not its path.
    """
    from ..mesh_io import read_trimesh

    path = str(DEMO) if path is None else path
    sc = Scene.from_trimesh(read_trimesh(path), displacement=displacement,
                            name=Path(path).stem)
    sc.meta["source"] = str(path)
    return sc
