"""The on-disk scene cache: ``$DISPBENCH_CACHE/scenes/<scene>-<key>.npz`` (default
``./.cache``), keyed by the scene family, its full parameter set (defaults filled in) and
``CACHE_VERSION``, so that any parameter change misses the cache."""

from __future__ import annotations

import hashlib
import inspect
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import write_npz_atomic
from ..scene import Scene

# Bump when a generator's output changes for the same parameters in a way the source hash
# below cannot see (e.g. a C++ evaluator change).
CACHE_VERSION = 1


def cache_dir() -> Path:
    """The folder of cached scenes: $DISPBENCH_CACHE/scenes, else ./.cache/scenes."""
    root = os.environ.get("DISPBENCH_CACHE")
    return (Path(root) if root else Path.cwd() / ".cache") / "scenes"


def full_params(fn: Callable[..., Scene], params: dict[str, Any]) -> dict[str, Any]:
    """``params`` with the generator's defaults filled in (TypeError on unknown names)."""
    bound = inspect.signature(fn).bind(**params)
    bound.apply_defaults()
    return dict(bound.arguments)


def source_hash(fn: Callable[..., Scene]) -> str:
    """Hash of the generator's module and the shared helpers: editing a generator misses."""
    from . import common

    h = hashlib.sha256()
    for mod in (inspect.getmodule(fn), common):
        try:
            h.update(inspect.getsource(mod).encode())  # type: ignore[arg-type]
        except (OSError, TypeError):  # no source (frozen install): the version alone
            h.update(getattr(mod, "__name__", "?").encode())
    return h.hexdigest()[:16]


def params_key(family: str, params: dict[str, Any], source: str = "") -> str:
    """The cache key of a family, its full parameters and its generator's source hash."""
    text = json.dumps({"scene": family, "params": params, "version": CACHE_VERSION,
                       "source": source}, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def cache_path(family: str, params: dict[str, Any], fn: Callable[..., Scene] | None = None) -> Path:
    """Where the scene of ``family`` with ``params`` (full) made by ``fn`` is cached."""
    src = source_hash(fn) if fn is not None else ""
    return cache_dir() / f"{family}-{params_key(family, params, src)}.npz"


def save(path: Path, scene: Scene) -> None:
    """Write ``scene`` to ``path`` atomically (a temporary file renamed into place)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    meta_arrays = {k: v for k, v in scene.meta.items() if isinstance(v, np.ndarray)}
    meta_plain = {k: v for k, v in scene.meta.items() if k not in meta_arrays}
    arrays: dict[str, Any] = {
        "vertices": scene.vertices, "faces": scene.faces, "normals": scene.normals,
        "spec": np.array(json.dumps(scene.displacement)), "name": np.array(scene.name),
        "meta": np.array(json.dumps(meta_plain)), "key": np.array(scene.key),
        **{f"meta_array.{k}": v for k, v in meta_arrays.items()},
    }
    if scene.uv is not None:
        arrays["uv"] = scene.uv
    write_npz_atomic(path, compressed=False, **arrays)


def load(path: Path) -> Scene | None:
    """The cached scene at ``path``, or None when it is missing, unreadable or stale (its
    rebuilt key differs from the stored one)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            for k in z.files:
                if k.startswith("meta_array."):
                    meta[k.removeprefix("meta_array.")] = z[k]
            sc = Scene(z["vertices"], z["faces"], z["normals"],
                       displacement=json.loads(str(z["spec"])),
                       uv=z["uv"] if "uv" in z.files else None, name=str(z["name"]), meta=meta)
            key = str(z["key"])
    except (OSError, ValueError, KeyError):
        return None
    return sc if sc.key == key else None
