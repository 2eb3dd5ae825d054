"""Markdown tables and the results README, generated from ``results/runs.csv`` (and, for the
direct/pretess agreement, from the raw per-ray outputs). Never runs a benchmark."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import metrics
from .results import read_rows, save_text_atomic
from .tables_cache import cache_table

NUMERIC = ("knob_value", "n_rays", "threads", "cores", "build_s", "trace_s_median",
           "trace_s_min", "repeats", "mrays_per_s", "memory_bytes", "peak_rss_bytes",
           "micro_triangles", "hit_agreement", "false_hits", "false_misses", "t_err_p50",
           "t_err_p99", "t_err_max", "normal_err_p50_deg", "normal_err_p99_deg", "mean_cells",
           "mean_steps", "mean_shells")
_SHORT = {"ok": None, "out of memory": "OOM", "timeout": "timeout", "error": "error",
          "crashed": "crashed"}
# Speed ratios quoted in the README (direct vs pretess, 1 thread, primary rays).
HEADLINE_N = (16, 64, 256)


def load_frame(results_dir: Path) -> pd.DataFrame:
    """runs.csv as a DataFrame with numeric columns parsed (``N`` numeric or NaN)."""
    df = pd.DataFrame(read_rows(Path(results_dir) / "runs.csv"))
    if df.empty:
        return df
    for c in df.columns:
        if c in NUMERIC or c.startswith("mean_"):
            df[c + "_num" if c == "knob_value" else c] = pd.to_numeric(df[c], errors="coerce")
    df["scene_label"] = [s if p in ("", "{}") else f"{s} {p}"
                         for s, p in zip(df["scene"], df["scene_params"], strict=True)]
    df["rayset_label"] = [_rayset_label(r, p)
                          for r, p in zip(df["rayset"], df["rayset_params"], strict=True)]
    df["method_label"] = [_method_label(m, k, p) for m, k, p in
                          zip(df["method"], df["knob"], df["params"], strict=True)]
    # Newest first, ok before failures: where a configuration appears twice, tables use it.
    df = df.assign(_bad=df["status"] != "ok").sort_values(["_bad", "date"],
                                                          ascending=[True, False])
    return df.drop(columns="_bad")


def _rayset_label(name: str, params: str) -> str:
    """``primary 96x96``, ``random n=8192 seed=1``, ``shadow of primary 96x96``."""
    try:
        p = json.loads(params) if params else {}
    except json.JSONDecodeError:
        return name

    def flat(q: dict[str, Any]) -> str:
        if set(q) >= {"width", "height"}:
            rest = {k: v for k, v in q.items() if k not in ("width", "height")}
            return " ".join([f"{q['width']}x{q['height']}", *(f"{k}={v}" for k, v in
                                                               sorted(rest.items()))])
        return " ".join(f"{k}={v}" for k, v in sorted(q.items()) if not isinstance(v, dict))

    text = " ".join(x for x in (name, flat(p)) if x)
    for k, v in sorted(p.items()):
        if isinstance(v, dict):
            text += f" of {k} {flat(v)}".rstrip()
    return text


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


def human_bytes(x: Any) -> str:
    """Bytes with a binary unit, 3 significant digits (empty for NaN)."""
    if x is None or pd.isna(x):
        return ""
    v = float(x)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(v) < 1024 or unit == "TiB":
            return f"{v:.3g} {unit}"
        v /= 1024
    return ""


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


def crossover_rows(df: pd.DataFrame, fast: str = "direct", slow: str = "pretess"
                   ) -> list[dict[str, Any]]:
    """Per scene, ray set and thread count: the smallest swept N from which ``fast`` traces
    faster than ``slow`` at every larger swept N where both ran, the N at which ``slow``
    first ran out of memory, and the speed ratios."""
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
        cross = None
        for i, lv in enumerate(both):
            if all(ratio[x] > 1 for x in both[i:]):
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
                    "levels": both, "ratio": ratio, "oom": oom_n,
                    "max_fit": fits["knob_value"].iloc[-1] if len(fits) else None,
                    "max_n": levels[-1] if levels else None})
    return out


def crossover_table(df: pd.DataFrame) -> str:
    """The crossover table: where direct overtakes pretess, and where pretess stops fitting."""
    rows = []
    for c in crossover_rows(df):
        cross = (f"N >= {c['crossover']}" if c["crossover"] is not None
                 else f"never (swept to N={c['levels'][-1]})" if c["levels"] else "n/a")
        oom = (f"N = {c['oom']}" if c["oom"] is not None
               else f"fits to N = {c['max_fit']}" if c["max_fit"] is not None else "n/a")
        ratios = ", ".join(f"N={lv}: {g(r)}" for lv, r in c["ratio"].items())
        rows.append([c["scene"], c["rayset"], c["threads"], cross, oom, ratios])
    head = ("# Crossover: direct vs pretess\n\n"
            "direct beats pretess = smallest swept N from which direct's median trace time is "
            "below pretess's at every larger swept N where both ran (same threads). "
            "ratio = pretess time / direct time (> 1: direct faster). pretess out of memory = "
            "smallest N where pretess refused or was killed for memory.\n\n")
    if not rows:
        return head + "No scene has both direct and pretess rows yet.\n"
    return head + md_table(["scene", "rays", "threads", "direct beats pretess",
                            "pretess out of memory", "ratio by N"], rows)


def agreement_rows(df: pd.DataFrame, results_dir: Path, a: str = "direct",
                   b: str = "pretess") -> list[list[Any]]:
    """Ray-by-ray agreement of ``a`` and ``b`` at equal N, from their raw outputs."""
    rows = []
    ok = df[df["status"] == "ok"]
    for (sc, rs, lv), sub in ok.groupby(["scene_label", "rayset_label", "knob_value"], sort=True):
        ra, rb = sub[sub["method_label"] == a], sub[sub["method_label"] == b]
        if ra.empty or rb.empty:
            continue
        ka = ra.sort_values("threads")["run_key"].iloc[0]
        kb = rb.sort_values("threads")["run_key"].iloc[0]
        pa, pb = (Path(results_dir) / "raw" / f"{k}.npz" for k in (ka, kb))
        if not (pa.exists() and pb.exists()):
            continue
        with np.load(pa) as za, np.load(pb) as zb:
            meta = json.loads(str(za["meta"]))
            ref_path = Path(meta["reference_path"])
            if not ref_path.exists():
                continue
            with np.load(ref_path) as zr:
                dirs = zr["directions"]
            m = metrics.pairwise(dict(za), dict(zb), dirs, float(meta["scene_size"]))
        rows.append([sc, rs, lv, g(100 * m["hit_agreement"], 6), g(100 * m["same_prim"], 6),
                     g(m["t_diff_p99"]), g(m["t_diff_max"]), g(m["normal_diff_p99_deg"])])
    rows.sort(key=lambda r: (r[0], r[1], float(r[2]) if str(r[2]).isdigit() else 1e18))
    return rows


def agreement_table(df: pd.DataFrame, results_dir: Path) -> str:
    """direct vs pretess at equal N, ray by ray."""
    head = ("# Agreement of direct with pretess at equal N (raw per-ray outputs)\n\n"
            "Both intersect the same level-N micro-surface, so they should agree ray by ray. "
            "t diff relative to scene size, on rays both hit.\n\n")
    rows = agreement_rows(df, results_dir)
    if not rows:
        return head + "No (scene, ray set, N) has ok rows of both methods yet.\n"
    return head + md_table(["scene", "rays", "N", "hit/miss agree %", "same triangle %",
                            "t diff p99", "t diff max", "normal diff p99 deg"], rows)


def _scene_rows(ok: pd.DataFrame, scene: str, method: str) -> pd.DataFrame:
    return ok[(ok["scene"] == scene) & (ok["method"] == method)]


def claims_table(df: pd.DataFrame) -> str:
    """The paper's claims beside what this project measured, with the reproducing command."""
    ok = df[df["status"] == "ok"]
    rows: list[list[str]] = []

    def add(claim: str, paper: str, ours: str, cmd: str) -> None:
        rows.append([claim, paper, ours, f"`{cmd}`"])

    d = ok[ok["method"] == "direct"]
    per_scene = []
    for sc, sub in d.groupby("scene"):
        if not sub["knob_value_num"].notna().any():
            continue
        lo, hi = sub["memory_bytes"].min(), sub["memory_bytes"].max()
        span = human_bytes(lo) if lo == hi else f"{human_bytes(lo)} to {human_bytes(hi)}"
        per_scene.append(f"{sc}: {span} for N = {g(sub['knob_value_num'].min())} to "
                         f"{g(sub['knob_value_num'].max())}")
    if per_scene:
        add("direct stores nothing per micro-triangle", "zero storage beyond the base mesh",
            "; ".join(per_scene), "make bench")
    pt = ok[(ok["method"] == "pretess") & (ok["micro_triangles"] > 0)]
    bpt_median = 75.0  # field.md's measured Embree figure, until pretess rows exist
    if len(pt):
        bpt = pt["memory_bytes"] / pt["micro_triangles"]
        big = pt["micro_triangles"] >= 1e5
        sel, which = (bpt[big], "runs with >= 1e5 triangles") if big.any() else (bpt, "all runs")
        bpt_median = float(sel.median())
        add("pre-tessellation memory grows as N^2 per base triangle", "(stated, not measured)",
            f"{g(bpt_median)} bytes per micro-triangle (median over {which})", "make bench")
    cross = crossover_rows(df)
    if cross:
        faster = [f"{c['scene']} {c['rayset']} at {c['threads']} thread(s) "
                  f"(from N = {c['crossover']})" for c in cross if c["crossover"] is not None]
        oom = sorted({f"{c['scene']} at N = {c['oom']}" for c in cross if c["oom"] is not None})
        add("pre-tessellation is faster when the displaced geometry is small",
            "(expected, not measured)",
            f"pretess faster at every N where it fits in {len(cross) - len(faster)} of "
            f"{len(cross)} (scene, ray set, threads) cases"
            + (f"; direct faster in {', '.join(faster)}" if faster else "")
            + (f"; pretess out of memory on {', '.join(oom)}" if oom else ""),
            "make bench; make bench SUITE=paper")
    pot = _scene_rows(ok, "pottery", "direct")
    if len(pot):
        at80 = pot[pot["knob_value_num"] == 80]
        r = (at80 if len(at80) else pot).sort_values("micro_triangles").iloc[-1]
        add("pottery: 4,680 base triangles at N = 80, about 30 million micro-triangles",
            "4,680 x 80^2 = 30.0 M",
            f"{g(r['micro_triangles'])} micro-triangles in {human_bytes(r['memory_bytes'])} "
            f"(direct, N = {r['knob_value']})", "make bench SUITE=paper")
    ter = _scene_rows(ok, "terrain", "direct")
    if len(ter):
        r = ter.sort_values("micro_triangles").iloc[-1]
        add("terrain: about 110,000 base triangles, N up to 3,162, about 10^12 potential "
            "micro-triangles (100 TB if stored)", "110,000 triangles; N <= 3,162",
            f"{g(r['micro_triangles'])} micro-triangles represented in "
            f"{human_bytes(r['memory_bytes'])} (direct, per-face N); storing them at "
            f"{g(bpt_median)} B/triangle would need "
            f"{human_bytes(r['micro_triangles'] * bpt_median)}", "make bench SUITE=paper")
    head = "## The paper's claims beside ours\n\n"
    if not rows:
        return head + "No ok rows yet.\n"
    return head + md_table(["claim", "paper", "measured here", "reproduce"], rows)


def readme(df: pd.DataFrame) -> str:
    """The generated results/README.md: machine, threads, headline numbers, the tables."""
    ok = df[df["status"] == "ok"]
    cpus = sorted(set(df["cpu"].dropna()) - {""})
    hosts = sorted(set(df["host"].dropna()) - {""})
    cores = sorted({int(c) for c in df["cores"].dropna()})
    threads = sorted({int(t) for t in df["threads"].dropna()})
    shas = sorted(set(df["git_sha"].dropna()) - {""})
    dirty = "true" in set(df.get("git_dirty", pd.Series(dtype=str)))
    dates = sorted(set(df["date"].dropna()) - {""})
    counts = df["status"].value_counts().to_dict()
    lines = [
        "# Benchmark results\n",
        "Generated by `dispbench bench` from `runs.csv`; do not edit by hand.\n",
        f"- machine: {', '.join(cpus) or '?'}; {', '.join(map(str, cores)) or '?'} cores; "
        f"host(s) {', '.join(hosts) or '?'}",
        f"- thread counts: {', '.join(map(str, threads))} (library thread variables pinned "
        "to the same count in each worker)",
        f"- code: git {', '.join(shas) or '?'}{' (dirty)' if dirty else ''}; suite(s) "
        f"{', '.join(sorted(set(df['suite'].dropna()) - {''})) or '?'}",
        f"- runs: {len(df)} ({', '.join(f'{v} {k}' for k, v in sorted(counts.items()))}); "
        f"{dates[0] if dates else '?'} to {dates[-1] if dates else '?'}",
        "",
        "## Headline: primary rays, 1 thread\n",
    ]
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
    if head_rows:
        lines.append(md_table(["scene", "rays", "method", "N", "Mrays/s", "build s", "memory",
                               "hit agr. %", "t err p99"], head_rows))
    else:
        lines.append("No ok primary-ray rows at 1 thread yet.\n")
    cr = [c for c in crossover_rows(df)
          if c["rayset"].startswith("primary") and c["threads"] == 1]
    if cr:
        lines.append("\n## direct vs pretess (primary rays, 1 thread)\n")
        for c in cr:
            rat = ", ".join(f"N={lv}: {g(c['ratio'][lv])}" for lv in c["ratio"]
                            if str(lv).isdigit() and int(lv) in HEADLINE_N)
            cross = f"N = {c['crossover']}" if c["crossover"] is not None else "no swept N"
            oom = f"N = {c['oom']}" if c["oom"] is not None else "no swept N"
            lines.append(f"- {c['scene']}, {c['rayset']}: direct faster from {cross}; "
                         f"pretess out of memory at {oom}; pretess/direct time {rat or 'n/a'}")
    lines += ["", claims_table(df), "",
              "Figures (paper and comparison plots): [figures/README.md](figures/README.md), "
              "regenerated by `make figures`.", "", "## Tables\n",
              "- [speed](tables/speed.md), [build time](tables/build.md), "
              "[memory](tables/memory.md), [accuracy](tables/accuracy.md), "
              "[crossover](tables/crossover.md), [direct vs pretess](tables/agreement.md)",
              "- every row with its environment: [runs.csv](runs.csv); raw per-ray outputs in "
              "`raw/` (git-ignored)", ""]
    return "\n".join(lines)


def gallery(results_dir: Path) -> str:
    """Every figure under ``results_dir/figures`` (as written by ``make figures``)."""
    pngs = sorted((Path(results_dir) / "figures").glob("*.png"))
    if not pngs:
        return "\n## Gallery\n\nNo figures yet: run `make figures`.\n"
    lines = ["", "## Gallery", "", "Regenerated by `make figures` from this directory's results; "
             "captions and render times in [figures/README.md](figures/README.md).", ""]
    for p in pngs:
        lines += [f"### {p.stem}", "", f"![{p.stem}](figures/{p.name})", ""]
    return "\n".join(lines)


def write_all(results_dir: Path) -> list[Path]:
    """Regenerate every table and the README from runs.csv; returns the files written."""
    results_dir = Path(results_dir)
    df = load_frame(results_dir)
    if df.empty:
        return []
    files = {
        "tables/speed.md": speed_table(df), "tables/build.md": build_table(df),
        "tables/memory.md": memory_table(df), "tables/accuracy.md": accuracy_table(df),
        "tables/crossover.md": crossover_table(df),
        "tables/agreement.md": agreement_table(df, results_dir),
        "tables/cache.md": cache_table(df),
        "README.md": readme(df) + gallery(results_dir),
    }
    out = []
    for name, text in files.items():
        p = results_dir / name
        save_text_atomic(p, text)
        out.append(p)
    return out


def summary(rows: Sequence[dict[str, Any]]) -> str:
    """A compact plain-text table of rows (printed at the end of ``dispbench bench``): one
    line per scene, ray set, method and thread count, Mrays/s by knob value (or the failure),
    then each distinct failure reason once."""
    if not rows:
        return "(no rows)"
    df = pd.DataFrame(list(rows))
    df["knob_value_num"] = pd.to_numeric(df["knob_value"], errors="coerce")
    df["mrays_per_s"] = pd.to_numeric(df.get("mrays_per_s"), errors="coerce")
    levels = _levels(df)
    heads = ["scene", "rays", "method", "thr"] + [f"{df['knob'].iloc[0]}={lv}" for lv in levels]
    body = []
    keys = ["scene", "rayset", "method", "threads"]
    for k, sub in df.groupby(keys, sort=True):
        line = [str(x) for x in k]
        for lv in levels:
            at = sub[sub["knob_value"] == lv]
            line.append(_cell(at.iloc[0], "mrays_per_s") if len(at) else "")
        body.append(line)
    widths = [max(len(str(x)) for x in col) for col in zip(heads, *body, strict=False)]
    fmt_row = "  ".join(f"{{:<{w}}}" for w in widths)
    text = ["Mrays/s (median of the repeats); OOM = out of memory",
            *(fmt_row.format(*r) for r in [heads, *body])]
    bad = df[df["status"] != "ok"]
    for (st, why), grp in bad.groupby(["status", "reason"], sort=True):
        text.append(f"  {len(grp)} x {st}: {why}")
    return "\n".join(text)
