"""Units every table, figure and caption shares: bytes in binary (IEC) units, and the bytes a
stored micro-triangle costs."""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

# Rows of the memory-model method this large measure the per-triangle cost, not the fixed overheads.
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
    """The bytes one stored micro-triangle costs in the memory model of the first registered
    method declaring one (``Method.bytes_per_micro_triangle``; harness/declared.py)."""
    from .declared import memory_model

    return memory_model()[1]


def bytes_per_micro_triangle(df: pd.DataFrame | None, where: str = "runs.csv"
                             ) -> tuple[float, str]:
    """Bytes per stored micro-triangle, and where the number comes from: the median of the
    ok rows with at least 10^5 triangles in ``df`` of the method whose memory model
    ``model_bytes_per_micro_triangle`` reads, when there are any, else that model."""
    from .declared import memory_model

    name, model = memory_model()
    if df is not None and not df.empty and {"method", "memory_bytes", "micro_triangles",
                                           "status"} <= set(df.columns):
        mt = pd.to_numeric(df["micro_triangles"], errors="coerce")
        ok = df[(df["method"] == name) & (df["status"].astype(str) == "ok")
                & (mt >= MIN_TRIANGLES_FOR_BYTES_PER_TRI)]
        if len(ok):
            bpt = float((pd.to_numeric(ok["memory_bytes"], errors="coerce")
                         / pd.to_numeric(ok["micro_triangles"], errors="coerce")).median())
            return bpt, f"{bpt:.0f} B/tri, median of {len(ok)} {name} run(s) in {where}"
    return model, f"~{model:.0f} B/tri, {name}'s memory model (no {name} run measured)"
