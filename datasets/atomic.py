"""The one atomic file writer every floor uses (scene cache, references, raw outputs,
runs.csv, tables, worker results): write to a temporary file in the target's folder, flush
it to disk, then ``os.replace`` it into place, so that a reader never sees half a file and an
interrupted writer leaves the old file (or none)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np


def write_atomic(path: Path | str, write: Callable[[IO[bytes]], Any]) -> None:
    """Call ``write(f)`` on a binary temporary file beside ``path``, then rename it there."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path | str, text: str) -> None:
    """Write UTF-8 text atomically."""
    data = text.encode()
    write_atomic(path, lambda f: f.write(data))


def write_npz_atomic(path: Path | str, compressed: bool = True, **arrays: Any) -> None:
    """Write an npz atomically (compressed unless told otherwise)."""
    save = np.savez_compressed if compressed else np.savez
    write_atomic(path, lambda f: save(f, **arrays))
