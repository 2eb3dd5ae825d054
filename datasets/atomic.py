"""The one atomic file writer every floor uses (scene cache, references, raw outputs,
runs.csv, tables, worker results, the CLI's outputs): write to a temporary file in the
target's folder, flush it to disk, then ``os.replace`` it into place, so that a reader never
sees half a file and a failed or interrupted writer (a full disk, Ctrl-C) leaves the old file,
or none.

A target that exists and is not a regular file (a device such as ``/dev/null``, a pipe) is
written in place instead: replacing it would remove the device.

The file gets the mode an ordinary ``open(path, "w")`` would give it (0666 less the process's
umask): the temporary file is created with ``os.open(..., 0o666)``, so the kernel applies the
umask, where ``tempfile.mkstemp`` would give 0600 whatever the umask.
"""

from __future__ import annotations

import errno
import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

# Mode asked for when the temporary file is created; the umask is taken off by the kernel.
FILE_MODE = 0o666


def _create_temp(folder: Path, name: str) -> tuple[int, Path]:
    """A new file beside the target, opened for writing, with a name no other writer holds."""
    for _ in range(100):
        tmp = folder / f".{name}.{secrets.token_hex(6)}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                         FILE_MODE)
        except FileExistsError:
            continue
        return fd, tmp
    raise FileExistsError(f"{folder}: no free temporary file name for {name!r}")


def write_atomic(path: Path | str, write: Callable[[IO[bytes]], Any]) -> None:
    """Call ``write(f)`` on a binary temporary file beside ``path``, then rename it there.

    Any failure (``OSError`` such as ENOSPC or EACCES, an exception of ``write``, Ctrl-C)
    removes the temporary file and propagates; ``path`` is then as it was before the call."""
    path = Path(path)
    if path.exists() and not path.is_file():
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        # A device or a pipe (/dev/null, /dev/stdout): written in place, never replaced by a
        # regular file (renaming onto /dev/null as root would remove the device).
        try:
            with open(path, "wb") as f:
                write(f)
        except OSError as e:
            if e.filename is None and e.errno is not None:
                raise type(e)(e.errno, e.strerror or os.strerror(e.errno), str(path)) from e
            raise
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # a file where the folder should be
        raise NotADirectoryError(errno.ENOTDIR, "a file is in the way of the folder",
                                 str(_file_in_the_way(path.parent))) from None
    fd, tmp = _create_temp(path.parent, path.name)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        if isinstance(e, OSError) and e.filename is None and e.errno is not None:
            # ENOSPC from write or fsync names no file: name the one being written.
            raise type(e)(e.errno, e.strerror or os.strerror(e.errno), str(path)) from e
        raise


def _file_in_the_way(folder: Path) -> Path:
    """The nearest ancestor of ``folder`` that exists and is not a folder."""
    for p in [folder, *folder.parents]:
        if p.exists():
            return p
    return folder


def write_text_atomic(path: Path | str, text: str) -> None:
    """Write UTF-8 text atomically."""
    data = text.encode()
    write_atomic(path, lambda f: f.write(data))


def write_bytes_atomic(path: Path | str, data: bytes) -> None:
    """Write bytes atomically."""
    write_atomic(path, lambda f: f.write(data))


def write_npz_atomic(path: Path | str, compressed: bool = True, **arrays: Any) -> None:
    """Write an npz atomically (compressed unless told otherwise)."""
    save = np.savez_compressed if compressed else np.savez
    write_atomic(path, lambda f: save(f, **arrays))


def write_npy_atomic(path: Path | str, array: Any) -> None:
    """Write one array as ``.npy`` atomically."""
    write_atomic(path, lambda f: np.save(f, np.asarray(array), allow_pickle=False))
