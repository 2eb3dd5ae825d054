"""Height maps from image files: PNG (1, 8 or 16 bit, normalised to [0, 1]), TIFF and EXR
(float, as stored).

Readers: Pillow for PNG (and other 8/16-bit formats Pillow opens), tifffile for TIFF, OpenEXR
for EXR. A file's rows are flipped so that the array's row 0 is the image's bottom row: the
texture's v = 0 is then at the bottom of the picture, as in the uv of OBJ and glTF files loaded
by trimesh. A colour image is accepted only when its colour channels are equal (a grey image
saved as RGB); an alpha channel is dropped.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np

_TIFF = (".tif", ".tiff")
_EXR = (".exr",)


def is_image_path(v: Any) -> bool:
    """True for a str or path-like naming an image file (not an array)."""
    return isinstance(v, (str, os.PathLike))


def file_sha256(path: str | os.PathLike[str]) -> str:
    """SHA-256 of a file's content (what scene and cache keys record for a file)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_height_image(path: str | os.PathLike[str], field: str = "image") -> np.ndarray:
    """The height map in ``path`` as a C-contiguous float64 (H, W) array, row 0 at the bottom.

    1-bit images are 0 and 1, 8-bit ones are divided by 255 and 16-bit ones by 65535
    (float TIFF and EXR are returned
    as stored). Errors are ValueErrors naming ``field`` and the file.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{field}: no such image file {str(p)!r}")
    suffix = p.suffix.lower()
    try:
        if suffix in _TIFF:
            img = _read_tiff(p)
        elif suffix in _EXR:
            img = _read_exr(p)
        else:
            img = _read_pillow(p)
        img = _grey(img)
    except ValueError as e:
        raise ValueError(f"{field}: image file {str(p)!r}: {e}") from None
    except Exception as e:  # the readers raise many types for malformed files
        raise ValueError(f"{field}: image file {str(p)!r} cannot be read "
                         f"({type(e).__name__}: {e})") from None
    if img.shape[0] < 1 or img.shape[1] < 1:
        raise ValueError(f"{field}: image file {str(p)!r} is empty")
    return np.ascontiguousarray(img[::-1], dtype=np.float64)


def _read_pillow(p: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(p) as im:
        mode = im.mode
        a = np.asarray(im)
    if mode == "1" or a.dtype == np.bool_:  # 1-bit: black 0, white 1 (not 1/255)
        return a.astype(np.float64)
    if a.dtype == np.uint8 or mode in ("L", "LA", "P", "RGB", "RGBA"):
        if mode == "P":
            raise ValueError("is a palette image; save the height map as greyscale")
        return a.astype(np.float64) / 255.0
    if mode.startswith("I;16") or a.dtype == np.uint16:
        return a.astype(np.float64) / 65535.0
    if mode == "I":  # Pillow's 32-bit container for 16-bit PNG data
        return a.astype(np.float64) / 65535.0
    if mode == "F":
        return a.astype(np.float64)
    raise ValueError(f"unsupported pixel mode {mode!r}")


def _read_tiff(p: Path) -> np.ndarray:
    import tifffile

    a = np.asarray(tifffile.imread(p))
    if a.dtype == np.uint8:
        return a.astype(np.float64) / 255.0
    if a.dtype == np.uint16:
        return a.astype(np.float64) / 65535.0
    if not np.issubdtype(a.dtype, np.floating):
        raise ValueError(f"unsupported sample type {a.dtype} (use 8/16-bit or float)")
    return a.astype(np.float64)


def _read_exr(p: Path) -> np.ndarray:
    import OpenEXR

    with OpenEXR.File(str(p)) as f:
        channels = {name: np.asarray(c.pixels) for name, c in f.channels().items()}
    for name in ("Y", "R", "RGB", "RGBA"):
        if name in channels:
            return channels[name].astype(np.float64)
    if len(channels) == 1:
        return next(iter(channels.values())).astype(np.float64)
    raise ValueError(f"no Y or R channel among {sorted(channels)}")


def _grey(a: np.ndarray) -> np.ndarray:
    if a.ndim == 2:
        return a
    if a.ndim != 3 or a.shape[2] not in (2, 3, 4):
        raise ValueError(f"expected a greyscale height map, got pixel array shape {a.shape}")
    colour = a[..., :3] if a.shape[2] >= 3 else a[..., :1]
    if colour.shape[2] == 3 and not (np.array_equal(colour[..., 0], colour[..., 1])
                                     and np.array_equal(colour[..., 0], colour[..., 2])):
        raise ValueError("has differing colour channels; a height map must be greyscale")
    return colour[..., 0]
