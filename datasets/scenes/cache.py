"""The on-disk scene cache: ``$DISPBENCH_CACHE/scenes/<scene>-<key>.npz`` (default
``./.cache``), keyed by the scene family, its full parameter set (defaults filled in), the
content of any file a parameter names, the generator's source and ``CACHE_VERSION``, so that
any change of input misses the cache.

Every cached file carries a SHA-256 digest of its arrays (``digest_arrays``); a file that is
truncated, empty, corrupt or edited fails the check on load, is reported with a warning and
rebuilt. The harness's reference cache uses the same digest."""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import warnings
from collections.abc import Callable, Mapping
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
    from .. import framing
    from . import common

    h = hashlib.sha256()
    for mod in (inspect.getmodule(fn), common, framing):
        try:
            h.update(inspect.getsource(mod).encode())  # type: ignore[arg-type]
        except (OSError, TypeError):  # no source (frozen install): the version alone
            h.update(getattr(mod, "__name__", "?").encode())
    return h.hexdigest()[:16]


def file_digests(params: Mapping[str, Any]) -> dict[str, str]:
    """SHA-256 of the content of every parameter that names an existing file (a
    bring-your-own mesh): an edited file must miss the cache even though its path is the same."""
    out: dict[str, str] = {}
    for k, v in sorted(params.items()):
        if isinstance(v, (str, os.PathLike)) and str(v) and Path(v).is_file():
            h = hashlib.sha256()
            with open(v, "rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    h.update(block)
            out[k] = h.hexdigest()
    return out


def params_key(family: str, params: dict[str, Any], source: str = "") -> str:
    """The cache key of a family, its full parameters, the content of the files they name and
    its generator's source hash."""
    text = json.dumps({"scene": family, "params": params, "version": CACHE_VERSION,
                       "source": source, "files": file_digests(params)},
                      sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def cache_path(family: str, params: dict[str, Any], fn: Callable[..., Scene] | None = None) -> Path:
    """Where the scene of ``family`` with ``params`` (full) made by ``fn`` is cached."""
    src = source_hash(fn) if fn is not None else ""
    return cache_dir() / f"{family}-{params_key(family, params, src)}.npz"


def digest_arrays(arrays: Mapping[str, Any]) -> str:
    """SHA-256 over the names, dtypes, shapes and bytes of ``arrays`` (sorted by name)."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def read_verified(path: Path) -> dict[str, np.ndarray]:
    """All arrays of an npz written with a ``digest`` member, after checking the digest;
    raises ValueError (naming the file) when it is unreadable, truncated or modified."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - BadZipFile, EOFError, zlib.error, OSError, ...
        raise ValueError(f"{path}: unreadable ({type(e).__name__}: {e})") from None
    stored = arrays.pop("digest", None)
    if stored is None:
        raise ValueError(f"{path}: no digest (written by an older version, or not by dispbench)")
    if str(stored) != digest_arrays(arrays):
        raise ValueError(f"{path}: digest mismatch (the file was modified or corrupted)")
    return arrays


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
    arrays["digest"] = np.array(digest_arrays(arrays))
    write_npz_atomic(path, compressed=False, **arrays)


def load(path: Path) -> Scene | None:
    """The cached scene at ``path``, or None when it is missing; a file that is unreadable,
    fails its digest or is stale (its rebuilt key differs from the stored one) gives a
    warning and None, so that the caller rebuilds and overwrites it."""
    if not path.is_file():
        return None
    try:
        z = read_verified(path)
        meta = json.loads(str(z["meta"]))
        for k in z:
            if k.startswith("meta_array."):
                meta[k.removeprefix("meta_array.")] = z[k]
        sc = Scene(z["vertices"], z["faces"], z["normals"],
                   displacement=json.loads(str(z["spec"])),
                   uv=z.get("uv"), name=str(z["name"]), meta=meta)
        key = str(z["key"])
    except (ValueError, KeyError) as e:
        warnings.warn(f"scene cache: {e}; rebuilding it", RuntimeWarning, stacklevel=2)
        return None
    if sc.key != key:
        warnings.warn(f"scene cache: {path}: stale (key {key}, rebuilt {sc.key}); rebuilding it",
                      RuntimeWarning, stacklevel=2)
        return None
    return sc
