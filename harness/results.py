"""``results/runs.csv``: one row per run, upserted by run key, sorted, fixed significant digits.

Rows are written as each run ends, through the atomic writer (datasets/atomic.py), so that
an interrupted sweep never leaves a half-written table.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..datasets.atomic import write_npz_atomic, write_text_atomic
from ..methods.level import PER_FACE

# Column groups of the results contract (docs/architecture.md, "Results").
# ``level`` is the knob value as an integer (0 where the row uses one level per face, then
# ``per_face`` is true), so that ``pandas.read_csv`` types it int64; ``knob_value`` keeps the
# text ("per-face" or the number) that older files have alone.
IDENTITY = ("run_key", "method", "knob", "knob_value", "level", "per_face", "params", "scene",
            "scene_params", "scene_key", "rayset", "rayset_params", "n_rays", "threads",
            "thread_env")
# ``suite_path``: the suite file as given on the command line, for a suite that is not
# built in (the reproducing command of a generated README names it).
ENVIRONMENT = ("git_sha", "git_dirty", "cpu", "cores", "host", "date", "python", "suite",
               "suite_path", "environment")
# The columns that name one result set: the machine and the code that measured a row. Rows
# of different sets are never pooled (docs/results.md).
SET_COLUMNS = ("host", "cpu", "git_sha", "git_dirty")
# A results folder's primary set (the one its tables show), pinned when its first rows are
# written (docs/results.md).
PRIMARY_FILE = "primary_set.json"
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
    """Scene, ray set, method, knob value (numbers first), params, threads, result set."""
    return (row.get("scene", ""), row.get("scene_params", ""), row.get("rayset", ""),
            row.get("rayset_params", ""), row.get("method", ""),
            _num(row.get("knob_value", "")), row.get("params", ""),
            _num(row.get("threads", "")), row.get("run_key", ""),
            *(row.get(c, "") for c in SET_COLUMNS))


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


def level_columns(knob_value: Any) -> dict[str, Any]:
    """``level`` (int, 0 for one level per face) and ``per_face`` of a knob value."""
    if knob_value == PER_FACE:
        return {"level": 0, "per_face": True}
    try:
        f = float(knob_value)
    except (TypeError, ValueError):
        return {"level": "", "per_face": ""}
    if not f.is_integer():
        return {"level": "", "per_face": ""}
    return {"level": int(f), "per_face": False}


def with_level(row: Mapping[str, Any]) -> dict[str, Any]:
    """``row`` with ``level`` and ``per_face`` filled from ``knob_value`` where they are
    missing (rows of files written before those columns)."""
    r = dict(row)
    if r.get("level") in (None, "") and "knob_value" in r:
        r.update(level_columns(r["knob_value"]))
    return r


def set_key(row: Mapping[str, Any]) -> tuple[str, ...]:
    """The result set of a row: (host, cpu, git_sha, git_dirty) as text."""
    return tuple("" if row.get(c) is None else fmt(row.get(c)) for c in SET_COLUMNS)


def read_primary(results_dir: Path) -> tuple[str, ...] | None:
    """The pinned primary set of a results folder (None when none is pinned or the file
    cannot be read)."""
    p = Path(results_dir) / PRIMARY_FILE
    try:
        d = json.loads(p.read_text())
        return tuple(str(d[c]) for c in SET_COLUMNS)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def write_primary(results_dir: Path, key: tuple[str, ...]) -> None:
    """Pin ``key`` as the primary set of ``results_dir``."""
    text = json.dumps(dict(zip(SET_COLUMNS, key, strict=True)), indent=1, sort_keys=True)
    write_text_atomic(Path(results_dir) / PRIMARY_FILE, text + "\n")


def write_rows(path: Path, rows: list[Mapping[str, Any]]) -> None:
    """Write all rows, sorted, atomically."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    formatted = [{k: (v if isinstance(v, str) else fmt(v)) for k, v in with_level(r).items()}
                 for r in rows]
    formatted.sort(key=sort_key)
    cols = columns_for(formatted)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in formatted:
        w.writerow({c: r.get(c, "") for c in cols})
    write_text_atomic(p, buf.getvalue())


def upsert(path: Path, row: Mapping[str, Any]) -> None:
    """Insert or replace the row with the same run_key in the same result set (machine and
    commit, ``set_key``), then rewrite the table: rows of other sets are kept."""
    key = set_key(row)
    rows: list[Mapping[str, Any]] = [r for r in read_rows(path)
                                     if r.get("run_key") != row["run_key"] or set_key(r) != key]
    rows.append(dict(row))
    write_rows(path, rows)


def finished_keys(path: Path, key: tuple[str, ...] | str | None = None) -> set[str]:
    """Run keys with a finished status (ok, out of memory, timeout), measured in result set
    ``key`` (``set_key``; a plain string matches the commit only) when one is given."""
    def mine(r: Mapping[str, Any]) -> bool:
        if key is None:
            return True
        if isinstance(key, str):
            return r.get("git_sha") == key
        return set_key(r) == tuple(key)
    return {r["run_key"] for r in read_rows(path) if r.get("status") in FINISHED and mine(r)}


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


def primary_key(rows: Iterable[Mapping[str, Any]], results_dir: Path | None = None
                ) -> tuple[str, ...] | None:
    """The result set a folder's tables show: the pinned one (``PRIMARY_FILE``) when it has
    rows, else the clean set (git_dirty false) with the most rows, ties to the one measured
    first; a folder with only dirty sets shows the largest of them. None without rows."""
    counts: dict[tuple[str, ...], int] = {}
    first: dict[tuple[str, ...], str] = {}
    for r in rows:
        k = set_key(r)
        counts[k] = counts.get(k, 0) + 1
        d = str(r.get("date") or "")
        first[k] = min(first.get(k, d), d)
    if not counts:
        return None
    pinned = read_primary(results_dir) if results_dir is not None else None
    if pinned in counts:
        return pinned
    clean = [k for k in counts if k[3] == "false"] or list(counts)
    return sorted(clean, key=lambda k: (-counts[k], first[k], k))[0]


def short_hash(*parts: Any, n: int = 4) -> str:
    """``n`` hex digits of a hash of ``parts`` (stable across processes)."""
    text = json.dumps([str(x) for x in parts], separators=(",", ":"))
    return hashlib.sha1(text.encode()).hexdigest()[:n]


def set_slug(key: Sequence[str]) -> str:
    """A folder name for a result set: ``vm-ca77cdf20448`` (``-dirty``), plus a short hash
    of the CPU so that two machines with one host name stay apart."""
    host, cpu, sha, dirty = (list(key) + ["", "", "", ""])[:4]
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in (host or "unknown"))
    return f"{safe}-{sha or 'unknown'}{'-dirty' if dirty == 'true' else ''}-{short_hash(cpu)}"


def raw_file(results_dir: Path, run_key: str, key: tuple[str, ...],
             primary: tuple[str, ...] | None) -> Path:
    """Where the raw per-ray outputs of a run are: ``raw/<run_key>.npz`` for the folder's
    primary set, ``raw/<set slug>/<run_key>.npz`` for any other set (so that a run on
    another machine or commit never replaces the primary set's outputs)."""
    raw = Path(results_dir) / "raw"
    return raw / f"{run_key}.npz" if primary is None or key == primary else (
        raw / set_slug(key) / f"{run_key}.npz")
