"""Input checks shared by scenes and ray sets: each error names the field and the index."""

from __future__ import annotations

from typing import Any

import numpy as np


def check_shape(name: str, a: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """Return ``a`` as a C-contiguous float64 array of ``shape`` (None: any length)."""
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: not a real numeric array ({e})") from None
    want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
    if arr.ndim != len(shape) or any(
        s is not None and s != d for s, d in zip(shape, arr.shape, strict=True)
    ):
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    return np.ascontiguousarray(arr)


def check_finite(name: str, a: np.ndarray) -> np.ndarray:
    """Raise naming the first row of ``a`` that holds NaN or inf."""
    bad = ~np.isfinite(a)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise ValueError(f"{name}: row {row} holds NaN or inf ({a[row].tolist()})")
    return a
