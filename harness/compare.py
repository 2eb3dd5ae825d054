"""``dispbench compare A B``: the same runs measured twice (two results folders, or two
result sets, machines or commits, of one folder) side by side.

A and B are each a results folder (its primary set: the one its tables show) or
``FOLDER@SELECTOR``, the set of that folder whose commit starts with SELECTOR, whose host is
SELECTOR, or whose folder name (``set_slug``) is SELECTOR. Rows match by run key (method,
parameters, scene, ray set, threads). Per matching pair: Mrays/s of each, the speed-up
(A's median trace time over B's), the verdict of ``tables.speed_verdict`` (the rule of the
README's speed sentences: both ok on the same rays, enough rays with hits, two repeats
each, repeat ranges apart), and B/A ratios of memory and build time.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import pandas as pd

from . import labels, tables
from .results import read_rows, save_text_atomic


def _split(spec: str) -> tuple[Path, str | None]:
    folder, sep, sel = str(spec).rpartition("@")
    if sep and folder:
        return Path(folder), sel
    return Path(spec), None


def select_set(spec: str) -> tuple[str, pd.DataFrame]:
    """(label, raw rows) of the result set ``spec`` names (module docstring)."""
    folder, sel = _split(spec)
    if not (folder / "runs.csv").is_file():
        raise ValueError(f"compare: no runs.csv in {folder}")
    rows = read_rows(folder / "runs.csv")
    if not rows:
        raise ValueError(f"compare: {folder / 'runs.csv'} has no rows")
    df = pd.DataFrame(rows).fillna("")
    keys = labels.set_keys(df)
    if sel is None:
        from .results import primary_key

        want = primary_key(rows, folder)
        match = [k == want for k in keys]
    else:
        match = [k[2].startswith(sel) or k[0] == sel or labels.set_slug(k) == sel
                 for k in keys]
        found = {k for k, m in zip(keys, match, strict=True) if m}
        if not found:
            raise ValueError(f"compare: {sel!r} names no result set of {folder}; its sets: "
                             f"{labels.describe(labels.set_slug(k) for k in set(keys))}")
        if len(found) > 1:
            raise ValueError(f"compare: {sel!r} names {len(found)} result sets of {folder} "
                             f"({labels.describe(labels.set_slug(k) for k in found)}); name "
                             "one by its folder name")
    sub = df[match]
    return f"{folder} [{labels.set_label(labels.set_keys(sub)[0])}]", sub


def _ratio(b: Any, a: Any) -> float:
    try:
        x, y = float(b), float(a)
    except (TypeError, ValueError):
        return math.nan
    return x / y if y and not (math.isnan(x) or math.isnan(y)) else math.nan


def compare_frames(a: pd.DataFrame, b: pd.DataFrame) -> pd.DataFrame:
    """One row per run key present in both: labels, Mrays/s, speed-up, verdict, ratios."""
    both = tables.prepare_frame(pd.concat([a.assign(_side="A"), b.assign(_side="B")],
                                          ignore_index=True))
    fa = both[both["_side"] == "A"].drop_duplicates("run_key").set_index("run_key")
    fb = both[both["_side"] == "B"].drop_duplicates("run_key").set_index("run_key")
    out = []
    for k in [k for k in fa.index if k in fb.index]:
        ra, rb = fa.loc[k], fb.loc[k]
        kind, why = tables.speed_verdict(ra, rb)
        verdict = {tables.FIRST: "A faster", tables.SECOND: "B faster",
                   tables.NO_DIFFERENCE: tables.NO_DIFFERENCE}.get(kind, f"no claim ({why})")
        if ra["scene_key"] and rb["scene_key"] and ra["scene_key"] != rb["scene_key"]:
            verdict = "no claim (scene content differs)"
        out.append({
            "run_key": k, "scene_label": ra["scene_label"], "rayset_label": ra["rayset_label"],
            "method_label": ra["method_label"], "knob_value": ra["knob_value"],
            "knob_value_num": ra["knob_value_num"], "threads": ra["threads"],
            "status_a": ra["status"], "status_b": rb["status"],
            "mrays_a": ra["mrays_per_s"], "mrays_b": rb["mrays_per_s"],
            "speedup": _ratio(ra["trace_s_median"], rb["trace_s_median"]),
            "verdict": verdict,
            "memory_ratio": _ratio(rb["memory_bytes"], ra["memory_bytes"]),
            "build_ratio": _ratio(rb["build_s"], ra["build_s"]),
        })
    df = pd.DataFrame(out)
    if df.empty:
        return df
    return df.sort_values(["scene_label", "rayset_label", "method_label", "threads",
                           "knob_value_num", "knob_value"], na_position="last")


def compare(spec_a: str, spec_b: str) -> str:
    """The markdown report of ``dispbench compare A B``."""
    la, a = select_set(spec_a)
    lb, b = select_set(spec_b)
    if set(map(tuple, labels.set_keys(a))) == set(map(tuple, labels.set_keys(b))) and (
            _split(spec_a)[0].resolve() == _split(spec_b)[0].resolve()):
        raise ValueError("compare: A and B are the same result set; name two, e.g. "
                         "FOLDER@<commit> FOLDER@<other commit>")
    df = compare_frames(a, b)
    only_a = len(set(a["run_key"]) - set(b["run_key"]))
    only_b = len(set(b["run_key"]) - set(a["run_key"]))
    lines = ["# Comparison", "", f"- A: {la}, {len(a)} row(s)", f"- B: {lb}, {len(b)} row(s)",
             f"- matching runs: {len(df)}; only in A: {only_a}; only in B: {only_b}",
             "- speed-up = A median trace time / B median trace time (above 1: B faster); "
             "verdict: the speed sentences' rule (both ok on the same "
             f">= {tables.MIN_RAYS_FOR_SPEED_CLAIM:,} rays with hits, two repeats each, "
             "repeat ranges apart); memory and build = B / A.", ""]
    if df.empty:
        return "\n".join(lines + ["No run is in both.", ""])
    g = tables.g
    rows = [[r["scene_label"], r["rayset_label"], r["method_label"], r["knob_value"],
             g(r["threads"]),
             g(r["mrays_a"]) if r["status_a"] == "ok" else r["status_a"],
             g(r["mrays_b"]) if r["status_b"] == "ok" else r["status_b"],
             g(r["speedup"]), r["verdict"], g(r["memory_ratio"]), g(r["build_ratio"])]
            for _, r in df.iterrows()]
    counts = df["verdict"].value_counts().to_dict()
    lines.append("Verdicts: " + "; ".join(f"{v} {k}" for k, v in sorted(counts.items())) + ".")
    return "\n".join(lines) + "\n" + tables.md_table(
        ["scene", "rays", "method", "N", "threads", "A Mrays/s", "B Mrays/s", "speed-up",
         "verdict", "memory B/A", "build B/A"], rows)


def _cmd_compare(args: argparse.Namespace) -> int:
    text = compare(args.a, args.b)
    if args.out:
        save_text_atomic(Path(args.out), text)
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


def add_parser(sub: Any) -> None:
    """Register ``dispbench compare``."""
    s = sub.add_parser("compare", help="compare the same runs across two results folders, "
                       "commits or machines", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("a", help="FOLDER or FOLDER@SELECTOR (commit prefix, host or set name)")
    s.add_argument("b", help="FOLDER or FOLDER@SELECTOR")
    s.add_argument("--out", help="write the markdown table to this file")
    s.set_defaults(fn=_cmd_compare)
