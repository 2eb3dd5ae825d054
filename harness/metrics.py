"""Accuracy metrics of a method's first hits against a reference, from raw per-ray arrays.

Everything here takes plain arrays (as stored in ``results/raw/*.npz`` and the reference
cache), so a new metric never needs a re-trace. Hit masks come from ``isfinite(t)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

ACCURACY_COLUMNS = ("hit_agreement", "false_hits", "false_misses", "n_common_hits",
                    "t_err_p50", "t_err_p99", "t_err_max",
                    "normal_err_p50_deg", "normal_err_p99_deg")


def _pct(x: np.ndarray, q: float) -> float:
    return float(np.percentile(x, q)) if x.size else float("nan")


def normal_angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle in degrees between rows of a and b (signed: a flipped normal is 180 degrees)."""
    na = np.linalg.norm(a, axis=1)
    nb = np.linalg.norm(b, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.einsum("ij,ij->i", a, b) / (na * nb)
    return np.degrees(np.arccos(np.clip(np.nan_to_num(c, nan=-1.0), -1.0, 1.0)))


def accuracy(t: np.ndarray, normal: np.ndarray, ref_t: np.ndarray, ref_normal: np.ndarray,
             directions: np.ndarray, scene_size: float) -> dict[str, float]:
    """Hit agreement and errors of (t, normal) against (ref_t, ref_normal).

    hit_agreement, false_hits (method hits, reference misses) and false_misses (the reverse)
    are fractions of all rays. On rays both hit: t error as a distance |t - t_ref| |d|
    relative to ``scene_size`` (p50, p99, max), normal error in degrees (p50, p99).
    """
    t = np.asarray(t, np.float64)
    ref_t = np.asarray(ref_t, np.float64)
    if t.shape != ref_t.shape:
        raise ValueError(f"t: shape {t.shape} does not match the reference's {ref_t.shape}")
    if not scene_size > 0:
        raise ValueError(f"scene_size: must be > 0, got {scene_size!r}")
    n = max(len(t), 1)
    hit, ref_hit = np.isfinite(t), np.isfinite(ref_t)
    both = hit & ref_hit
    dist = np.abs(t[both] - ref_t[both]) * np.linalg.norm(np.asarray(directions)[both], axis=1)
    rel = dist / scene_size
    ang = normal_angles_deg(np.asarray(normal)[both], np.asarray(ref_normal)[both])
    return {
        "hit_agreement": float(np.count_nonzero(hit == ref_hit)) / n,
        "false_hits": float(np.count_nonzero(hit & ~ref_hit)) / n,
        "false_misses": float(np.count_nonzero(~hit & ref_hit)) / n,
        "n_common_hits": int(np.count_nonzero(both)),
        "t_err_p50": _pct(rel, 50),
        "t_err_p99": _pct(rel, 99),
        "t_err_max": float(rel.max()) if rel.size else float("nan"),
        "normal_err_p50_deg": _pct(ang, 50),
        "normal_err_p99_deg": _pct(ang, 99),
    }


def counter_means(counters: Mapping[str, np.ndarray]) -> dict[str, float]:
    """Mean of each per-ray counter, as ``mean_<name>`` (cells, steps, shells, ...)."""
    return {f"mean_{k}": float(np.mean(v)) if len(v) else float("nan")
            for k, v in sorted(counters.items())}


def pairwise(a: Mapping[str, Any], b: Mapping[str, Any], directions: np.ndarray,
             scene_size: float) -> dict[str, float]:
    """Ray-by-ray agreement of two methods' raw outputs (e.g. direct and pretess at one N).

    ``a`` and ``b`` hold t, prim and normal. Returns the fraction of rays agreeing on hit or
    miss, the fraction of common hits on the same base triangle, and the t difference
    (relative to ``scene_size``) and normal difference on common hits.
    """
    acc = accuracy(a["t"], a["normal"], b["t"], b["normal"], directions, scene_size)
    both = np.isfinite(np.asarray(a["t"])) & np.isfinite(np.asarray(b["t"]))
    same_prim = np.asarray(a["prim"])[both] == np.asarray(b["prim"])[both]
    return {
        "hit_agreement": acc["hit_agreement"],
        "only_first": acc["false_hits"],
        "only_second": acc["false_misses"],
        "n_common_hits": acc["n_common_hits"],
        "same_prim": float(same_prim.mean()) if same_prim.size else float("nan"),
        "t_diff_p99": acc["t_err_p99"],
        "t_diff_max": acc["t_err_max"],
        "normal_diff_p99_deg": acc["normal_err_p99_deg"],
    }
