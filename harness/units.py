"""Units every table, figure and caption shares: bytes in binary (IEC) units, and the bytes a
stored micro-triangle costs."""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

# Pretess rows this large measure the per-triangle cost, not the fixed overheads.
MIN_TRIANGLES_FOR_BYTES_PER_TRI = 1e5


def human_bytes(x: Any) -> str:
    """Bytes in binary units to 3 significant digits: 1536 -> '1.5 KiB' (empty for NaN)."""
    if x is None or (isinstance(x, float) and math.isnan(x)) or pd.isna(x):
        return ""
    v = float(x)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(v) < 1024 or unit == "PiB":
            if unit == "B":
                return f"{v:.0f} B"
            text = f"{v:.3g}"
            # 1000 to 1023 of a unit: '1000 KiB', never '1e+03 KiB'.
            return f"{v:.0f} {unit}" if "e" in text else f"{text} {unit}"
        v /= 1024
    return ""


def bytes_tick_formatter() -> Any:
    """A matplotlib tick formatter writing bytes as ``human_bytes`` does ('32 KiB', '1 GiB'):
    plain numbers with their IEC unit on every tick, never '1e+06'."""
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter(lambda v, _pos: human_bytes(v) if v > 0 else "0 B")


def model_bytes_per_micro_triangle() -> float:
    """pretess's own memory model on a welded grid (about half a vertex per triangle):
    Embree's vertex and index buffers plus its BVH estimate (methods/pretess/method.py)."""
    from ..methods.pretess.method import (
        BVH_BYTES_PER_TRI,
        EMBREE_TRIANGLE_BYTES,
        EMBREE_VERTEX_BYTES,
    )

    return 0.5 * EMBREE_VERTEX_BYTES + EMBREE_TRIANGLE_BYTES + BVH_BYTES_PER_TRI


def bytes_per_micro_triangle(df: pd.DataFrame | None, where: str = "runs.csv"
                             ) -> tuple[float, str]:
    """Bytes per stored micro-triangle, and where the number comes from: the median of the
    ok pretess rows with at least 10^5 triangles in ``df`` when there are any, else pretess's
    memory model."""
    if df is not None and not df.empty and {"method", "memory_bytes", "micro_triangles",
                                           "status"} <= set(df.columns):
        mt = pd.to_numeric(df["micro_triangles"], errors="coerce")
        ok = df[(df["method"] == "pretess") & (df["status"].astype(str) == "ok")
                & (mt >= MIN_TRIANGLES_FOR_BYTES_PER_TRI)]
        if len(ok):
            bpt = float((pd.to_numeric(ok["memory_bytes"], errors="coerce")
                         / pd.to_numeric(ok["micro_triangles"], errors="coerce")).median())
            return bpt, f"{bpt:.0f} B/tri, median of {len(ok)} pretess run(s) in {where}"
    bpt = model_bytes_per_micro_triangle()
    return bpt, f"~{bpt:.0f} B/tri, pretess's memory model (no pretess run measured)"
