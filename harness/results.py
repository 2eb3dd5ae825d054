"""``results/runs.csv``: one row per run, upserted by run key, sorted, fixed significant digits.

Rows are written as each run ends, through the atomic writer (datasets/atomic.py), so that
an interrupted sweep never leaves a half-written table.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ..datasets.atomic import write_npz_atomic, write_text_atomic

# Column groups of the results contract (docs/architecture.md, "Results").
IDENTITY = ("run_key", "method", "knob", "knob_value", "params", "scene", "scene_params",
            "scene_key", "rayset", "rayset_params", "n_rays", "threads", "thread_env")
ENVIRONMENT = ("git_sha", "git_dirty", "cpu", "cores", "host", "date", "python", "suite",
               "environment")
# trace_s_min and trace_s_max: the fastest and slowest of the timed repeats (the spread a
# speed claim must exceed, harness/tables.py ``speed_verdict``).
# refine_s: the median seconds of an optional precision step a method times apart from its
# trace (pretess's double refinement; 0 for the others), excluded from trace_s_* (docs/timing.md).
TIMING = ("build_s", "trace_s_median", "trace_s_min", "trace_s_max", "repeats", "warmup",
          "mrays_per_s", "refine_s")
SIZE = ("memory_bytes", "peak_rss_bytes", "rss_before_prepare_bytes", "micro_triangles")
ACCURACY = ("reference", "hit_agreement", "false_hits", "false_misses", "n_common_hits",
            "t_err_p50", "t_err_p99", "t_err_max", "normal_err_p50_deg", "normal_err_p99_deg")
COUNTERS = ("mean_cells", "mean_steps", "mean_shells")
TAIL = ("stats", "status", "reason", "wall_s")
COLUMNS = IDENTITY + ENVIRONMENT + TIMING + SIZE + ACCURACY + COUNTERS + TAIL

# Statuses of a finished run (skipped on rerun); "error" and "crashed" are retried.
FINISHED = ("ok", "out of memory", "timeout")
SIG_DIGITS = 4


def fmt(v: Any) -> str:
    """A cell: floats to SIG_DIGITS significant digits, NaN/None empty, ints as ints."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return ""
        if v.is_integer() and abs(v) < 1e15:
            return str(int(v))
        return f"{v:.{SIG_DIGITS}g}"
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True, separators=(",", ":"))
    return str(v)


def _num(s: str) -> tuple[int, float, str]:
    try:
        return (0, float(s), "")
    except ValueError:
        return (1, 0.0, s)


def sort_key(row: Mapping[str, str]) -> tuple[Any, ...]:
    """Scene, ray set, method, knob value (numbers first), params, threads."""
    return (row.get("scene", ""), row.get("scene_params", ""), row.get("rayset", ""),
            row.get("rayset_params", ""), row.get("method", ""),
            _num(row.get("knob_value", "")), row.get("params", ""),
            _num(row.get("threads", "")), row.get("run_key", ""))


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a runs.csv (empty when the file does not exist)."""
    p = Path(path)
    if not p.exists():
        return []
    with p.open(newline="") as f:
        return list(csv.DictReader(f))


def columns_for(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """The contract's columns, plus any extra counters (``mean_*``) before the tail."""
    extra = sorted({k for r in rows for k in r if k not in COLUMNS and k.startswith("mean_")})
    head = [c for c in COLUMNS if c not in TAIL]
    return head + extra + list(TAIL)


def write_rows(path: Path, rows: list[Mapping[str, Any]]) -> None:
    """Write all rows, sorted, atomically."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    formatted = [{k: (v if isinstance(v, str) else fmt(v)) for k, v in r.items()} for r in rows]
    formatted.sort(key=sort_key)
    cols = columns_for(formatted)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in formatted:
        w.writerow({c: r.get(c, "") for c in cols})
    write_text_atomic(p, buf.getvalue())


def upsert(path: Path, row: Mapping[str, Any]) -> None:
    """Insert or replace the row with the same run_key, then rewrite the table."""
    rows: list[Mapping[str, Any]] = [r for r in read_rows(path)
                                     if r.get("run_key") != row["run_key"]]
    rows.append(dict(row))
    write_rows(path, rows)


def finished_keys(path: Path, git_sha: str | None = None) -> set[str]:
    """Run keys with a finished status (ok, out of memory, timeout), measured by commit
    ``git_sha`` when one is given."""
    return {r["run_key"] for r in read_rows(path) if r.get("status") in FINISHED
            and (git_sha is None or r.get("git_sha") == git_sha)}


def reference_of_raw(meta: Mapping[str, Any], cache_dir: Path) -> Path:
    """The cached reference a raw output was scored against. Raw files store its location
    relative to the cache folder (``<cache>/references/...``), so they stay valid in any
    checkout; an absolute path (raw files written before that) is returned unchanged."""
    p = Path(meta["reference_path"])
    return p if p.is_absolute() else Path(cache_dir) / p


def save_npz_atomic(path: Path, **arrays: Any) -> None:
    """Write a compressed npz atomically."""
    write_npz_atomic(path, **arrays)


def save_text_atomic(path: Path, text: str) -> None:
    """Write text atomically."""
    write_text_atomic(path, text)
