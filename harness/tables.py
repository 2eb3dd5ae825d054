"""Markdown tables and the results README, generated from ``results/runs.csv`` (and, for the
agreement of the reference method with the reference baseline, from the raw per-ray outputs).
Never runs a benchmark. Which methods a table sets against which is what they declare
(``Method.crossover_role``, read through harness/declared.py); no method is named here."""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import declared, labels, metrics, results
from .results import fmt, read_rows, reference_of_raw, save_text_atomic
from .tables_cache import cache_table
from .units import bytes_per_micro_triangle, human_bytes

NUMERIC = ("knob_value", "n_rays", "threads", "cores", "build_s", "trace_s_median",
           "trace_s_min", "trace_s_max", "repeats", "n_common_hits", "mrays_per_s",
           "memory_bytes", "peak_rss_bytes",
           "micro_triangles", "hit_agreement", "false_hits", "false_misses", "t_err_p50",
           "t_err_p99", "t_err_max", "normal_err_p50_deg", "normal_err_p99_deg", "mean_cells",
           "mean_steps", "mean_shells")
_SHORT = {"ok": None, "out of memory": "OOM", "timeout": "timeout", "error": "error",
          "crashed": "crashed"}
# Speed ratios quoted in the README (each displaced method vs each baseline, 1 thread,
# primary rays).
HEADLINE_N = (16, 64, 256)
# A sentence may call one method faster only from rows with at least this many rays.
MIN_RAYS_FOR_SPEED_CLAIM = 10_000
# Verdicts of ``speed_verdict``.
FIRST, SECOND, NO_DIFFERENCE, NO_CLAIM = "first", "second", "no measurable difference", None


def prepare_frame(df: pd.DataFrame) -> pd.DataFrame:
    """Rows of a runs.csv (text cells) with numeric columns parsed (``knob_value_num``, and
    ``level``/``per_face`` derived where an older file lacks them), the short labels of
    harness/labels.py (``scene_label``, ``rayset_label`` unique per full identity,
    ``method_label``) and the result set of each row (``set_label``, ``set_slug``)."""
    if df.empty:
        return df
    df = df.copy()
    if "level" not in df.columns or "per_face" not in df.columns:
        lv = [results.level_columns(v) for v in df.get("knob_value", pd.Series("", df.index))]
        df["level"] = [x["level"] for x in lv]
        df["per_face"] = [fmt(x["per_face"]) for x in lv]
    else:
        missing = df["level"].fillna("").astype(str) == ""
        for i in df.index[missing]:
            x = results.level_columns(df.at[i, "knob_value"])
            df.at[i, "level"], df.at[i, "per_face"] = x["level"], fmt(x["per_face"])
    for c in df.columns:
        if c in NUMERIC or c.startswith("mean_"):
            df[c + "_num" if c == "knob_value" else c] = pd.to_numeric(df[c], errors="coerce")
    for c in ("scene", "scene_params", "scene_key", "rayset", "rayset_params", "params",
              "knob", *results.SET_COLUMNS, "suite", "suite_path", "date", "status"):
        if c not in df.columns:
            df[c] = ""
        df[c] = df[c].fillna("").astype(str)
    df["scene_label"] = labels.scene_labels(df)
    df["rayset_label"] = labels.rayset_labels(df)
    df["method_label"] = [_method_label(m, k, p) for m, k, p in
                          zip(df["method"], df["knob"], df["params"], strict=True)]
    keys = labels.set_keys(df)
    df["set_label"] = [labels.set_label(k) for k in keys]
    df["set_slug"] = [labels.set_slug(k) for k in keys]
    # Newest first, ok before failures: where a configuration appears twice, tables use it.
    df = df.assign(_bad=df["status"] != "ok").sort_values(["_bad", "date"],
                                                          ascending=[True, False])
    return df.drop(columns="_bad")


def load_all(results_dir: Path) -> pd.DataFrame:
    """Every row of ``results_dir/runs.csv``, every result set, prepared (``prepare_frame``),
    with ``primary`` true on the rows of the set the folder's tables show."""
    rows = read_rows(Path(results_dir) / "runs.csv")
    df = prepare_frame(pd.DataFrame(rows))
    if df.empty:
        return df
    pk = results.primary_key(rows, results_dir)
    df["primary"] = [k == pk for k in labels.set_keys(df)]
    return df


def load_frame(results_dir: Path, all_sets: bool = False) -> pd.DataFrame:
    """runs.csv as a DataFrame with numeric columns parsed (``N`` numeric or NaN), labels
    unique per scene and ray-set identity, and, unless ``all_sets``, only the rows of the
    folder's primary result set (one machine, one commit: ``results.primary_key``); rows of
    other sets are reported apart (``other_sets``), never pooled."""
    df = load_all(results_dir)
    if df.empty or all_sets:
        return df
    return df[df["primary"]]


def other_sets(results_dir: Path) -> list[tuple[str, pd.DataFrame]]:
    """(set label, rows) of every result set of ``results_dir`` but the primary one."""
    df = load_all(results_dir)
    if df.empty:
        return []
    rest = df[~df["primary"]]
    return [(str(sub["set_label"].iloc[0]), sub)
            for _, sub in rest.groupby("set_slug", sort=True)]


def rayset_label(name: str, params: str) -> str:
    """``primary 96x96``, ``random count=8192 seed=1``, ``shadow offset=0.002 of primary
    96x96``: a ray set with all its parameters (``labels.rayset_full_label``)."""
    return labels.rayset_full_label(name, params)


def _method_label(method: str, knob: str, params: str) -> str:
    try:
        p = json.loads(params) if params else {}
    except json.JSONDecodeError:
        return method
    extra = {k: v for k, v in p.items() if k not in (knob, "threads")}
    return method + "".join(f" {k}={v}" for k, v in sorted(extra.items()))


def g(x: Any, digits: int = 3) -> str:
    """A number to ``digits`` significant digits; empty for NaN."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return f"{float(x):.{digits}g}"


def md_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub Markdown table."""
    out = ["", "| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def _levels(sub: pd.DataFrame) -> list[str]:
    vals = sub[["knob_value", "knob_value_num"]].drop_duplicates()
    vals = vals.sort_values("knob_value_num", na_position="last")
    return list(dict.fromkeys(vals["knob_value"]))


def _cell(row: pd.Series, col: str, scale: float = 1.0, digits: int = 3) -> str:
    st = _SHORT.get(row["status"], row["status"])
    if st:
        return st
    v = row[col]
    return g(v * scale if not pd.isna(v) else v, digits)


def _pivot(sub: pd.DataFrame, col: str, by_threads: bool = True, scale: float = 1.0
           ) -> tuple[list[str], list[list[str]]]:
    keys = (["method_label", "threads"] if by_threads else ["method_label"])
    combos = sub[keys].drop_duplicates().sort_values(keys).itertuples(index=False)
    combos = [tuple(c) for c in combos]
    heads = ["N"] + [f"{c[0]} t{int(c[1])}" if by_threads else c[0] for c in combos]
    rows = []
    for lv in _levels(sub):
        r = [lv]
        for c in combos:
            m = sub[(sub["knob_value"] == lv) & (sub["method_label"] == c[0])]
            if by_threads:
                m = m[m["threads"] == c[1]]
            r.append(_cell(m.iloc[0], col, scale) if len(m) else "")
        rows.append(r)
    return heads, rows


def speed_table(df: pd.DataFrame) -> str:
    """Mrays/s (median over repeats) per scene and ray set: N x (method, threads)."""
    out = ["# Trace speed: Mrays/s (median of the repeats)\n",
           "\nEach cell: one isolated run. OOM = refused or killed for memory.\n"]
    for (sc, rs), sub in df.groupby(["scene_label", "rayset_label"], sort=True):
        n = sub["n_rays"].dropna()
        out.append(f"\n## {sc}, {rs} ({int(n.max()) if len(n) else '?'} rays)\n")
        out.append(md_table(*_pivot(sub, "mrays_per_s")))
    return "".join(out)


def build_table(df: pd.DataFrame) -> str:
    """Build (prepare) seconds per scene: N x (method, threads), median over ray sets."""
    out = ["# Build time: seconds in prepare()\n"]
    for sc, sub in df.groupby("scene_label", sort=True):
        agg = _agg_over_raysets(sub, "build_s", ["method_label", "threads"])
        out.append(f"\n## {sc}\n")
        out.append(md_table(*_pivot(agg, "build_s")))
    return "".join(out)


def _agg_over_raysets(sub: pd.DataFrame, col: str, keys: list[str],
                      how: str = "median") -> pd.DataFrame:
    rows = []
    for _, grp in sub.groupby([*keys, "knob_value"], sort=False):
        ok = grp[grp["status"] == "ok"]
        r = (ok if len(ok) else grp).iloc[0].copy()
        if len(ok):
            r[col] = getattr(ok[col], how)()
        rows.append(r)
    return pd.DataFrame(rows)


def memory_table(df: pd.DataFrame) -> str:
    """memory_bytes, peak RSS and micro-triangles per scene and method (lowest thread count)."""
    out = ["# Memory\n\n",
           "memory = what the method reports holding (`memory_bytes`); peak RSS = the whole "
           "isolated worker process (interpreter, scene and rays included), max over ray sets."
           "\n"]
    for sc, sub in df.groupby("scene_label", sort=True):
        sub = sub[sub["threads"] == sub["threads"].min()]
        methods = sorted(sub["method_label"].unique())
        heads = ["N", "micro-triangles"]
        for m in methods:
            heads += [f"{m} memory", f"{m} B/micro-tri", f"{m} peak RSS"]
        rows = []
        for lv in _levels(sub):
            at = sub[sub["knob_value"] == lv]
            micro = at["micro_triangles"].max()
            r = [lv, "" if pd.isna(micro) else str(int(micro))]
            for m in methods:
                mm = at[at["method_label"] == m]
                if not len(mm):
                    r += ["", "", ""]
                    continue
                ok = mm[mm["status"] == "ok"]
                if not len(ok):
                    st = _SHORT.get(mm.iloc[0]["status"], mm.iloc[0]["status"])
                    r += [st, "", human_bytes(mm["peak_rss_bytes"].max())]
                    continue
                mem = ok["memory_bytes"].max()
                mt = ok["micro_triangles"].max()
                r += [human_bytes(mem), g(mem / mt if mt else float("nan")),
                      human_bytes(ok["peak_rss_bytes"].max())]
            rows.append(r)
        out.append(f"\n## {sc}\n")
        out.append(md_table(heads, rows))
    return "".join(out)


def accuracy_table(df: pd.DataFrame) -> str:
    """Accuracy against the reference per scene and ray set (lowest thread count)."""
    out = ["# Accuracy against the scene's reference\n\n",
           "hit agr. = % of rays agreeing on hit/miss; FH/FM = % false hits/misses; t p99/max "
           "= |t - t_ref| |d| / scene size on common hits; n p99 = normal error, degrees.\n"]
    for (sc, rs), sub in df.groupby(["scene_label", "rayset_label"], sort=True):
        sub = sub[sub["threads"] == sub["threads"].min()]
        ref = ", ".join(sorted(set(sub["reference"].dropna()) - {""}))
        heads = ["method", "N", "hit agr. %", "FH %", "FM %", "t p50", "t p99", "t max",
                 "n p99 deg", "cells/ray", "steps/ray"]
        rows = []
        for m in sorted(sub["method_label"].unique()):
            for lv in _levels(sub[sub["method_label"] == m]):
                r = sub[(sub["method_label"] == m) & (sub["knob_value"] == lv)].iloc[0]
                if r["status"] != "ok":
                    rows.append([m, lv, _SHORT.get(r["status"], r["status"])] + [""] * 8)
                    continue
                rows.append([m, lv, g(100 * r["hit_agreement"], 5), g(100 * r["false_hits"]),
                             g(100 * r["false_misses"]), g(r["t_err_p50"]), g(r["t_err_p99"]),
                             g(r["t_err_max"]), g(r["normal_err_p99_deg"]),
                             g(r.get("mean_cells", float("nan"))),
                             g(r.get("mean_steps", float("nan")))])
        out.append(f"\n## {sc}, {rs} (reference: {ref or '?'})\n")
        out.append(md_table(heads, rows))
    return "".join(out)


def _num_of(row: pd.Series, col: str) -> float:
    v = pd.to_numeric(pd.Series([row.get(col)]), errors="coerce").iloc[0]
    return float(v)


def speed_verdict(a: pd.Series, b: pd.Series) -> tuple[str | None, str]:
    """Whether row ``a`` or ``b`` traced measurably faster, and why (or why no claim).

    A claim needs both rows ok on the same rays (same scene, ray set and ray count) with
    hits (n_common_hits > 0 in each: rays that hit nothing measure no traversal), at least
    MIN_RAYS_FOR_SPEED_CLAIM rays, at least two timed repeats each, and repeat ranges
    [trace_s_min, trace_s_max] that do not overlap; overlapping ranges are "no measurable
    difference". Returns (FIRST | SECOND |
    NO_DIFFERENCE | NO_CLAIM, reason)."""
    if a.get("status") != "ok" or b.get("status") != "ok":
        return NO_CLAIM, "not both ok"
    if (a.get("scene_label"), a.get("rayset_label")) != (b.get("scene_label"),
                                                         b.get("rayset_label")):
        return NO_CLAIM, "different rays"
    na, nb = _num_of(a, "n_rays"), _num_of(b, "n_rays")
    if not (na == nb and na >= MIN_RAYS_FOR_SPEED_CLAIM):
        return NO_CLAIM, f"fewer than {MIN_RAYS_FOR_SPEED_CLAIM:,} rays"
    if not (_num_of(a, "n_common_hits") > 0 and _num_of(b, "n_common_hits") > 0):
        return NO_CLAIM, "no ray hit (nothing traversed)"
    if not (_num_of(a, "repeats") >= 2 and _num_of(b, "repeats") >= 2):
        return NO_CLAIM, "a single repeat has no spread"
    lo_a, hi_a = _num_of(a, "trace_s_min"), _num_of(a, "trace_s_max")
    lo_b, hi_b = _num_of(b, "trace_s_min"), _num_of(b, "trace_s_max")
    if any(math.isnan(x) for x in (lo_a, hi_a, lo_b, hi_b)):
        return NO_CLAIM, "spread of repeats not recorded"
    if hi_a < lo_b:
        return FIRST, "repeat ranges apart"
    if hi_b < lo_a:
        return SECOND, "repeat ranges apart"
    return NO_DIFFERENCE, "repeat ranges overlap"


def crossover_rows(df: pd.DataFrame, fast: str | None = None, slow: str | None = None
                   ) -> list[dict[str, Any]]:
    """Per scene, ray set and thread count: the speed verdict (``speed_verdict``) of ``fast``
    against ``slow`` at each swept N where both ran, the smallest swept N from which ``fast``
    is measurably faster at every larger such N, the N at which ``slow`` first ran out of
    memory, and the ratios of median trace times. ``fast`` and ``slow`` default to
    ``declared.reference_pair()``."""
    ref_fast, ref_slow = declared.reference_pair()
    fast, slow = fast or ref_fast, slow or ref_slow
    out = []
    for (sc, rs, th), sub in df.groupby(["scene_label", "rayset_label", "threads"], sort=True):
        a = sub[sub["method_label"] == fast].drop_duplicates("knob_value").set_index("knob_value")
        b = sub[sub["method_label"] == slow].drop_duplicates("knob_value").set_index("knob_value")
        if a.empty or b.empty:
            continue
        levels = [lv for lv in _levels(sub) if lv in a.index and lv in b.index]
        both = [lv for lv in levels
                if a.loc[lv, "status"] == "ok" and b.loc[lv, "status"] == "ok"]
        ratio = {lv: b.loc[lv, "trace_s_median"] / a.loc[lv, "trace_s_median"] for lv in both}
        verdict = {lv: speed_verdict(a.loc[lv], b.loc[lv]) for lv in both}
        cross = None
        for i, lv in enumerate(both):
            if all(verdict[x][0] == FIRST for x in both[i:]):
                cross = lv
                break
        sc_rows = df[(df["scene_label"] == sc) & (df["method_label"] == slow)]
        oom = sc_rows[sc_rows["status"] == "out of memory"]
        oom_n = None
        if len(oom):
            oom_n = oom.sort_values("knob_value_num")["knob_value"].iloc[0]
        fits = sc_rows[sc_rows["status"] == "ok"].sort_values("knob_value_num")
        if not both and oom_n is None:
            continue
        out.append({"scene": sc, "rayset": rs, "threads": int(th), "crossover": cross,
                    "levels": both, "ratio": ratio, "verdict": verdict, "oom": oom_n,
                    "max_fit": fits["knob_value"].iloc[-1] if len(fits) else None,
                    "max_n": levels[-1] if levels else None})
    return out


def _and(names: Sequence[str]) -> str:
    """'a', 'a and b', 'a, b and c'."""
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"


def _with_rows(df: pd.DataFrame, names: Sequence[str]) -> list[str]:
    """The methods of ``names`` with rows in ``df``, in that order."""
    have = set(df["method_label"]) if "method_label" in df.columns else set()
    return [m for m in names if m in have]


def crossover_table(df: pd.DataFrame) -> str:
    """The crossover tables: where each displaced-surface method overtakes each baseline
    (``crossover_role``), and where the baseline stops fitting; one table per baseline with
    rows (the reference baseline's when none has)."""
    slows = _with_rows(df, declared.baselines()) or [declared.reference_pair()[1]]
    return "\n".join(_crossover_table(df, slow) for slow in slows)


def _crossover_table(df: pd.DataFrame, slow: str) -> str:
    """The crossover table of every displaced-surface method against ``slow``."""
    fasts = declared.displaced_methods()
    rows = []
    for fast in fasts:
        for c in crossover_rows(df, fast, slow):
            claims = {v[0] for v in c["verdict"].values()} - {NO_CLAIM}
            cross = (f"N >= {c['crossover']}" if c["crossover"] is not None
                     else "at no swept N" if claims else "no claim" if c["levels"] else "n/a")
            oom = (f"N = {c['oom']}" if c["oom"] is not None
                   else f"fits to N = {c['max_fit']}" if c["max_fit"] is not None else "n/a")
            ratios = ", ".join(f"N={lv}: {g(r)}" for lv, r in c["ratio"].items())
            verdicts = "; ".join(f"N={lv}: {_verdict_word(v, fast, slow)}"
                                 for lv, v in c["verdict"].items())
            rows.append([fast, c["scene"], c["rayset"], c["threads"], cross, oom, ratios,
                         verdicts])
    shown = _with_rows(df, fasts) or fasts
    head = (f"# Crossover: {_and(shown)} vs {slow}\n\n"
            "verdict = which method traced measurably faster at that N: both rows ok on the "
            f"same >= {MIN_RAYS_FOR_SPEED_CLAIM:,} rays with hits, and the ranges of their "
            "repeat times (trace_s_min to trace_s_max) apart; overlapping ranges = no "
            f"measurable difference; otherwise no claim, with the reason. beats {slow} "
            "= smallest swept N from which the method is measurably faster at every larger "
            f"swept N where both ran (same threads). ratio = {slow} median time / the "
            f"method's median time. {slow} out of memory = smallest N where {slow} refused "
            "or was killed for memory.\n\n")
    if not rows:
        return head + (f"No scene has rows of {slow} and of one of "
                       f"{', '.join(fasts)} yet.\n")
    return head + md_table(["method", "scene", "rays", "threads", f"beats {slow}",
                            f"{slow} out of memory", "ratio by N", "verdict by N"], rows)


def _verdict_word(v: tuple[str | None, str], first: str, second: str) -> str:
    kind, why = v
    if kind == FIRST:
        return f"{first} faster"
    if kind == SECOND:
        return f"{second} faster"
    if kind == NO_DIFFERENCE:
        return NO_DIFFERENCE
    return f"no claim ({why})"


def speed_sentence(c: dict[str, Any], first: str | None = None, second: str | None = None
                   ) -> str:
    """One evidence-backed sentence about a crossover row: which method is measurably faster
    at which N, or that there is no measurable difference, or why nothing is claimed
    (``first`` and ``second`` default to ``declared.reference_pair()``)."""
    ref_first, ref_second = declared.reference_pair()
    first, second = first or ref_first, second or ref_second
    by: dict[str, list[str]] = {}
    for lv, v in c["verdict"].items():
        by.setdefault(_verdict_word(v, first, second), []).append(str(lv))
    parts = []
    if c["crossover"] is not None:
        parts.append(f"{first} measurably faster from N = {c['crossover']}")
    for word in (f"{first} faster", f"{second} faster", NO_DIFFERENCE):
        if word in by and not (word == f"{first} faster" and c["crossover"] is not None):
            said = word.replace(" faster", " measurably faster")
            parts.append(f"{said} at N = {', '.join(by[word])}")
    claimless = {w: lv for w, lv in by.items() if w.startswith("no claim")}
    for word, lv in claimless.items():
        parts.append(f"{word} at N = {', '.join(lv)}")
    if c["oom"] is not None:
        parts.append(f"{second} out of memory from N = {c['oom']}")
    return "; ".join(parts) if parts else "no comparable rows"


def agreement_rows(df: pd.DataFrame, results_dir: Path, a: str | None = None,
                   b: str | None = None, cache_dir: Path = Path(".cache"),
                   skipped: dict[str, int] | None = None, raw_dir: Path | None = None
                   ) -> list[list[Any]]:
    """Ray-by-ray agreement of ``a`` and ``b`` (default: ``declared.reference_pair()``) at
    equal N, from their raw outputs. Pairs that cannot be compared (a raw output or the
    cached reference missing, or a file that cannot be read) are counted by reason into
    ``skipped``, the unreadable ones with a warning."""
    ref_a, ref_b = declared.reference_pair()
    a, b = a or ref_a, b or ref_b
    rows = []
    skipped = {} if skipped is None else skipped
    ok = df[df["status"] == "ok"]
    for (sc, rs, lv), sub in ok.groupby(["scene_label", "rayset_label", "knob_value"], sort=True):
        ra, rb = sub[sub["method_label"] == a], sub[sub["method_label"] == b]
        if ra.empty or rb.empty:
            continue
        ka = ra.sort_values("threads")["run_key"].iloc[0]
        kb = rb.sort_values("threads")["run_key"].iloc[0]
        raw = Path(raw_dir) if raw_dir is not None else Path(results_dir) / "raw"
        pa, pb = (raw / f"{k}.npz" for k in (ka, kb))
        if not (pa.exists() and pb.exists()):
            skipped["raw output missing"] = skipped.get("raw output missing", 0) + 1
            continue
        try:
            with np.load(pa, allow_pickle=False) as za, np.load(pb, allow_pickle=False) as zb:
                meta = json.loads(str(za["meta"]))
                ref_path = reference_of_raw(meta, cache_dir)
                if not ref_path.exists():
                    skipped["reference missing"] = skipped.get("reference missing", 0) + 1
                    continue
                with np.load(ref_path, allow_pickle=False) as zr:
                    dirs = zr["directions"]
                m = metrics.pairwise(dict(za), dict(zb), dirs, float(meta["scene_size"]))
        except Exception as e:  # noqa: BLE001 - BadZipFile, EOFError, KeyError, ValueError...
            why = "unreadable raw or reference file"
            skipped[why] = skipped.get(why, 0) + 1
            warnings.warn(f"agreement: skipped {pa.name} / {pb.name}: {type(e).__name__}: "
                          f"{' '.join(str(e).split())[:200]}", RuntimeWarning, stacklevel=2)
            continue
        rows.append([sc, rs, lv, g(100 * m["hit_agreement"], 6), g(100 * m["same_prim"], 6),
                     g(m["t_diff_p99"]), g(m["t_diff_max"]), g(m["normal_diff_p99_deg"])])
    rows.sort(key=lambda r: (r[0], r[1], float(r[2]) if str(r[2]).isdigit() else 1e18))
    return rows


def agreement_table(df: pd.DataFrame, results_dir: Path, cache_dir: Path = Path(".cache"),
                    raw_dir: Path | None = None) -> str:
    """The reference method against the reference baseline (``declared.reference_pair()``)
    at equal N, ray by ray; pairs that cannot be compared are counted."""
    a, b = declared.reference_pair()
    head = (f"# Agreement of {a} with {b} at equal N (raw per-ray outputs)\n\n"
            "Both intersect the same level-N micro-surface, so they should agree ray by ray. "
            "t diff relative to scene size, on rays both hit.\n\n")
    skipped: dict[str, int] = {}
    rows = agreement_rows(df, results_dir, cache_dir=cache_dir, skipped=skipped,
                          raw_dir=raw_dir)
    raw = Path(raw_dir) if raw_dir is not None else Path(results_dir) / "raw"
    note = ""
    if skipped:
        note = ("\nNot compared: " + "; ".join(f"{k} (scene, ray set, N) pair(s), {why}"
                                               for why, k in sorted(skipped.items()))
                + f" (raw outputs in `{raw}`, references under "
                f"`{cache_dir}`; `make bench` writes both).\n")
    if not rows:
        return head + "No (scene, ray set, N) has ok rows of both methods compared.\n" + note
    return head + md_table(["scene", "rays", "N", "hit/miss agree %", "same triangle %",
                            "t diff p99", "t diff max", "normal diff p99 deg"], rows) + note


def _shown(path: Path | str) -> str:
    """A folder as a command would name it: relative to the working directory when inside."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve())) if p.is_absolute() else str(p)
    except ValueError:
        return str(p)


def reproduce_commands(df: pd.DataFrame, results_dir: Path | str = "results") -> list[str]:
    """The exact commands that write ``df``'s rows into ``results_dir``: one ``dispbench
    bench`` per suite (a suite file by the path it was given as)."""
    if df.empty:
        return []
    pairs = sorted(set(zip(_text(df, "suite"), _text(df, "suite_path"), strict=True)))
    out = []
    for suite, path in pairs:
        name = path or suite or "default"
        out.append(f"dispbench bench --suite {name} --results {_shown(results_dir)}")
    return list(dict.fromkeys(out))


def _cmd_of(sub: pd.DataFrame, results_dir: Path | str) -> str:
    return "; ".join(reproduce_commands(sub, results_dir)) or "dispbench bench"


def claims_table(df: pd.DataFrame, results_dir: Path | str = "results") -> str:
    """The paper's claims beside what this project measured (one phrase per scene identity,
    ``scene_label``), with the command that reproduces each row into ``results_dir``."""
    ok = df[df["status"] == "ok"]
    rows: list[list[str]] = []

    def add(claim: str, paper: str, ours: str, sub: pd.DataFrame) -> None:
        rows.append([claim, paper, ours, f"`{_cmd_of(sub, results_dir)}`"])

    ref, base = declared.reference_pair()
    model = declared.memory_model()[0]
    d = ok[ok["method"] == ref]
    per_scene = []
    for sc, sub in d.groupby("scene_label"):
        if not sub["knob_value_num"].notna().any():
            continue
        lo, hi = sub["memory_bytes"].min(), sub["memory_bytes"].max()
        span = human_bytes(lo) if lo == hi else f"{human_bytes(lo)} to {human_bytes(hi)}"
        nlo, nhi = sub["knob_value_num"].min(), sub["knob_value_num"].max()
        ns = f"N = {g(nlo)}" if nlo == nhi else f"N = {g(nlo)} to {g(nhi)}"
        per_scene.append(f"{sc}: {span} for {ns}")
    if per_scene:
        add(f"{ref} stores nothing per micro-triangle", "zero storage beyond the base mesh",
            "; ".join(per_scene), d)
    bpt_median, bpt_source = bytes_per_micro_triangle(df)
    if (ok["method"] == model).any():
        add("pre-tessellation memory grows as N^2 per base triangle", "(stated, not measured)",
            bpt_source, ok[ok["method"] == model])
    cross = crossover_rows(df)
    if cross:
        def kinds(c: dict[str, Any]) -> set[str | None]:
            return {v[0] for v in c["verdict"].values()}

        claimed = [c for c in cross if kinds(c) - {NO_CLAIM}]
        pt_all = [c for c in claimed if kinds(c) == {SECOND}]
        faster = [f"{c['scene']} {c['rayset']} at {c['threads']} thread(s) "
                  f"(from N = {c['crossover']})" for c in claimed if c["crossover"] is not None]
        same = [c for c in claimed if NO_DIFFERENCE in kinds(c)]
        oom = sorted({f"{c['scene']} at N = {c['oom']}" for c in cross if c["oom"] is not None})
        parts = []
        if claimed:
            parts.append(f"of {len(claimed)} (scene, ray set, threads) cases with evidence, "
                         f"{base} measurably faster at every compared N in {len(pt_all)}")
        if faster:
            parts.append(f"{ref} measurably faster in {', '.join(faster)}")
        if same:
            parts.append(f"no measurable difference at some N in {len(same)}")
        if len(cross) > len(claimed):
            parts.append(f"no speed claim in {len(cross) - len(claimed)} of {len(cross)} "
                         f"cases (fewer than {MIN_RAYS_FOR_SPEED_CLAIM:,} rays, no hits, a "
                         "single repeat or no recorded spread; see tables/crossover.md)")
        if oom:
            parts.append(f"{base} out of memory on {', '.join(oom)}")
        text = "; ".join(parts)
        add("pre-tessellation is faster when the displaced geometry is small",
            "(expected, not measured)", text, ok[ok["method"].isin((ref, base))])
    for sc, pot in ok[(ok["scene"] == "pottery") & (ok["method"] == ref)].groupby(
            "scene_label"):
        at80 = pot[pot["knob_value_num"] == 80]
        r = (at80 if len(at80) else pot).sort_values("micro_triangles").iloc[-1]
        add("pottery: 4,680 base triangles at N = 80, about 30 million micro-triangles",
            "4,680 x 80^2 = 30.0 M",
            f"{sc}: {g(r['micro_triangles'])} micro-triangles in "
            f"{human_bytes(r['memory_bytes'])} ({ref}, N = {r['knob_value']})", pot)
    for sc, ter in ok[(ok["scene"] == "terrain") & (ok["method"] == ref)].groupby(
            "scene_label"):
        r = ter.sort_values("micro_triangles").iloc[-1]
        add("terrain: about 110,000 base triangles, N up to 3,162, about 10^12 potential "
            "micro-triangles (100 TB if stored)", "110,000 triangles; N <= 3,162",
            f"{sc}: {g(r['micro_triangles'])} micro-triangles represented in "
            f"{human_bytes(r['memory_bytes'])} ({ref}, per-face N); storing them would need "
            f"{human_bytes(r['micro_triangles'] * bpt_median)} ({bpt_source})", ter)
    head = "## The paper's claims beside ours\n\n"
    if not rows:
        return head + "No ok rows yet.\n"
    return head + md_table(["claim", "paper", "measured here", "reproduce"], rows)


def _text(df: pd.DataFrame, col: str) -> pd.Series:
    """Column ``col`` as text ("" where missing or NaN)."""
    if col not in df.columns:
        return pd.Series("", index=df.index, dtype=str)
    return df[col].fillna("").astype(str)


def _header(df: pd.DataFrame, results_dir: Path | str) -> list[str]:
    cpus = sorted(set(_text(df, "cpu")) - {""})
    hosts = sorted(set(_text(df, "host")) - {""})
    cores = sorted({int(float(c)) for c in set(_text(df, "cores")) - {""}})
    threads = sorted({int(t) for t in df["threads"].dropna()})
    shas = sorted(set(_text(df, "git_sha")) - {""})
    dirty = "true" in set(_text(df, "git_dirty"))
    dates = sorted(set(_text(df, "date")) - {""})
    counts = df["status"].value_counts().to_dict()
    cmds = reproduce_commands(df, results_dir)
    at = f"on a checkout of git {', '.join(shas)}" if shas else "on this code"
    return [
        f"- machine: {', '.join(cpus) or '?'}; {', '.join(map(str, cores)) or '?'} cores; "
        f"host(s) {', '.join(hosts) or '?'}",
        f"- thread counts: {', '.join(map(str, threads))} (library thread variables pinned "
        "to the same count in each worker)",
        f"- code: git {', '.join(shas) or '?'}{' (dirty)' if dirty else ''}; suite(s) "
        f"{', '.join(sorted(set(_text(df, 'suite')) - {''})) or '?'}",
        f"- runs: {len(df)} ({', '.join(f'{v} {k}' for k, v in sorted(counts.items()))}); "
        f"{dates[0] if dates else '?'} to {dates[-1] if dates else '?'}",
        f"- reproduce ({at}): " + "; ".join(f"`{c}`" for c in cmds),
    ]


def headline(df: pd.DataFrame) -> str:
    """The headline table: ok primary-ray rows at 1 thread, at N in HEADLINE_N."""
    ok = df[df["status"] == "ok"]
    prim = ok[(ok["rayset"] == "primary") & (ok["threads"] == 1)]
    head_rows = []
    for (sc, rs, m), sub in prim.groupby(["scene_label", "rayset_label", "method_label"],
                                         sort=True):
        for n in HEADLINE_N:
            at = sub[sub["knob_value_num"] == n]
            if len(at):
                r = at.iloc[0]
                head_rows.append([sc, rs, m, n, g(r["mrays_per_s"]), g(r["build_s"]),
                                  human_bytes(r["memory_bytes"]), g(100 * r["hit_agreement"], 5),
                                  g(r["t_err_p99"])])
    if not head_rows:
        n_prim = int(((ok["rayset"] == "primary") & (ok["threads"] == 1)).sum())
        return (f"No ok primary-ray rows at 1 thread and N in {', '.join(map(str, HEADLINE_N))}"
                f" ({n_prim} ok primary-ray row(s) at 1 thread at other N: see "
                "tables/speed.md).\n" if n_prim else
                "No ok primary-ray rows at 1 thread yet.\n")
    return md_table(["scene", "rays", "method", "N", "Mrays/s", "build s", "memory",
                     "hit agr. %", "t err p99"], head_rows)


TABLE_FILES = ("speed", "build", "memory", "accuracy", "crossover", "agreement", "cache")


def readme(df: pd.DataFrame, results_dir: Path | str = "results",
           others: Sequence[tuple[str, pd.DataFrame]] = ()) -> str:
    """The generated results/README.md: machine, threads, the reproducing command, headline
    numbers, the tables, and each other result set of the folder in a section of its own."""
    ok = df[df["status"] == "ok"]
    lines = [
        "# Benchmark results\n",
        "Generated by `dispbench bench` from `runs.csv`; do not edit by hand. Every table and "
        "sentence below comes from one result set (one machine, one commit)"
        + (f"; {len(others)} other set(s) in runs.csv are reported apart at the end" if others
           else "") + ".\n",
        *_header(df, results_dir),
        "",
        "## Headline: primary rays, 1 thread\n",
        headline(df),
    ]
    for slow in _with_rows(df, declared.baselines()):
        for fast in declared.displaced_methods():
            cr = [c for c in crossover_rows(df, fast, slow)
                  if c["rayset"].startswith("primary") and c["threads"] == 1]
            if cr:
                lines.append(f"\n## {fast} vs {slow} (primary rays, 1 thread)\n")
            for c in cr:
                rat = ", ".join(f"N={lv}: {g(c['ratio'][lv])}" for lv in c["ratio"]
                                if str(lv).isdigit() and int(lv) in HEADLINE_N)
                lines.append(f"- {c['scene']}, {c['rayset']}: {speed_sentence(c, fast, slow)}"
                             + (f"; {slow}/{fast} median time {rat}" if rat else ""))
    del ok
    lines += ["", claims_table(df, results_dir), "",
              "Figures (paper and comparison plots): [figures/README.md](figures/README.md), "
              f"regenerated by `{figures_command(results_dir)}`.", "", "## Tables\n",
              "- [speed](tables/speed.md), [build time](tables/build.md), "
              "[memory](tables/memory.md), [accuracy](tables/accuracy.md), "
              "[crossover](tables/crossover.md), "
              f"[{' vs '.join(declared.reference_pair())}](tables/agreement.md)",
              "- every row with its environment: [runs.csv](runs.csv); raw per-ray outputs in "
              "`raw/` (git-ignored: `make bench` writes them; `dispbench bench "
              "--recompute-metrics` rescores from them)", ""]
    if others:
        lines += ["## Other result sets in runs.csv (not in the tables above)\n",
                  "Rows of another machine, another commit or a dirty tree: kept in runs.csv, "
                  "never pooled with the set above into a median or a verdict. Each set has "
                  "its own tables (`dispbench compare` sets two of them side by side).\n"]
        for label, sub in others:
            slug = str(sub["set_slug"].iloc[0])
            links = ", ".join(f"[{t}](tables/sets/{slug}/{t}.md)" for t in TABLE_FILES)
            lines += [f"### {label}\n", *_header(sub, results_dir), f"- tables: {links}", "",
                      headline(sub), ""]
    return "\n".join(lines)


def set_tables(df: pd.DataFrame, results_dir: Path, cache_dir: Path = Path(".cache"),
               raw_dir: Path | None = None) -> dict[str, str]:
    """The markdown tables of one result set, by name (``TABLE_FILES``)."""
    return {
        "speed": speed_table(df), "build": build_table(df), "memory": memory_table(df),
        "accuracy": accuracy_table(df), "crossover": crossover_table(df),
        "agreement": agreement_table(df, results_dir, cache_dir, raw_dir),
        "cache": cache_table(df),
    }


def figures_command(results_dir: Path | str) -> str:
    """The command that regenerates a folder's figures."""
    shown = _shown(results_dir)
    return "make figures" if shown == "results" else f"dispbench figures --results {shown}"


def gallery(results_dir: Path) -> str:
    """Every figure under ``results_dir/figures`` (as written by ``make figures``)."""
    pngs = sorted((Path(results_dir) / "figures").glob("*.png"))
    if not pngs:
        return f"\n## Gallery\n\nNo figures yet: run `{figures_command(results_dir)}`.\n"
    lines = ["", "## Gallery", "", f"Regenerated by `{figures_command(results_dir)}` from this "
             "directory's results; "
             "captions and render times in [figures/README.md](figures/README.md).", ""]
    for p in pngs:
        lines += [f"### {p.stem}", "", f"![{p.stem}](figures/{p.name})", ""]
    return "\n".join(lines)


def write_all(results_dir: Path, cache_dir: Path = Path(".cache")) -> list[Path]:
    """Regenerate every table and the README from runs.csv (and, for the agreement table,
    the raw outputs and the references cached under ``cache_dir``); returns the files. The
    tables show the folder's primary result set; every other set gets its own tables under
    ``tables/sets/<set>/`` and a section of the README."""
    results_dir = Path(results_dir)
    everything = load_all(results_dir)
    if everything.empty:
        return []
    if results.read_primary(results_dir) is None:
        # Pin the set these tables show, so that a later, larger set of another machine or
        # commit is reported beside it instead of taking its place.
        results.write_primary(results_dir, labels.set_keys(
            everything[everything["primary"]].head(1))[0])
    df = everything[everything["primary"]]
    rest = everything[~everything["primary"]]
    others = [(str(sub["set_label"].iloc[0]), sub)
              for _, sub in rest.groupby("set_slug", sort=True)]
    files = {f"tables/{k}.md": v for k, v in set_tables(df, results_dir, cache_dir).items()}
    for _, sub in others:
        slug = str(sub["set_slug"].iloc[0])
        files.update({f"tables/sets/{slug}/{k}.md": v for k, v in set_tables(
            sub, results_dir, cache_dir, results_dir / "raw" / slug).items()})
    files["README.md"] = readme(df, results_dir, others) + gallery(results_dir)
    out = []
    for name, text in files.items():
        p = results_dir / name
        save_text_atomic(p, text)
        out.append(p)
    return out


def summary(rows: Sequence[dict[str, Any]]) -> str:
    """A compact plain-text table of rows (printed at the end of ``dispbench bench``): one
    line per scene identity, ray set, method and thread count (short labels, one per full
    identity: harness/labels.py), Mrays/s by knob value (or the failure), then each distinct
    failure reason once. Rows of several result sets (machines, commits) get a block each."""
    if not rows:
        return "(no rows)"
    raw = pd.DataFrame([{k: (v if isinstance(v, str) else fmt(v)) for k, v in r.items()}
                        for r in rows])
    full = prepare_frame(raw)
    text = ["Mrays/s (median of the repeats); OOM = out of memory"]
    blocks = list(full.groupby("set_label", sort=True))
    for set_name, df in blocks:
        if len(blocks) > 1:
            text.append(f"[{set_name}]")
        levels = _levels(df)
        heads = (["scene", "rays", "method", "thr"]
                 + [f"{df['knob'].iloc[0]}={lv}" for lv in levels])
        body = []
        keys = ["scene_label", "rayset_label", "method_label", "threads"]
        for k, sub in df.groupby(keys, sort=True):
            line = [str(x) if not isinstance(x, float) else g(x) for x in k]
            for lv in levels:
                at = sub[sub["knob_value"] == lv]
                line.append(_cell(at.iloc[0], "mrays_per_s") if len(at) else "")
            body.append(line)
        widths = [max(len(str(x)) for x in col) for col in zip(heads, *body, strict=False)]
        fmt_row = "  ".join(f"{{:<{w}}}" for w in widths)
        text += [fmt_row.format(*r) for r in [heads, *body]]
        bad = df[df["status"] != "ok"]
        if "reason" in bad.columns:
            for (st, why), grp in bad.fillna({"reason": ""}).groupby(["status", "reason"],
                                                                     sort=True):
                text.append(f"  {len(grp)} x {st}: {why}")
    return "\n".join(text)
