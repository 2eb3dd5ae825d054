"""The geometry-cache table (``results/tables/cache.md``): the geometry-cache method's hit
rate, tessellations per 1,000 rays, speed and peak bytes per (budget, ray order), beside its
declared ``references`` on the same rays, against the warm unlimited cache (kept 100 %) of the
same rays, and the anchor of issue 27: the warm cache holding every face against the baseline
among its references. The method is the first registered one declaring ``references``
(``Method``; harness/declared.py); "x <displaced>" is its first displaced-surface reference,
"x <baseline>" its first baseline. Read from runs.csv; never runs a benchmark.

A row's budget is its ``budget_fraction`` (of the whole tessellation's bytes) or its
``budget_mb``; its order is the ray set's ``order`` (or that of the primary rays it derives
from), ``given`` when unset.
"""

from __future__ import annotations

import json
import math
from typing import Any

import pandas as pd

from . import declared


def subject() -> tuple[str, tuple[str, ...], str, str] | None:
    """(the cache method, its references, its first displaced-surface reference, its first
    baseline reference), or None when no registered method declares references."""
    names = declared.with_references()
    if not names:
        return None
    m = names[0]
    refs = tuple(declared.declared(m, "references", ()))

    def first(role: str) -> str:
        of = [r for r in refs if declared.declared(r, "crossover_role") == role]
        if not of:
            raise ValueError(f"{m}.references: {refs} holds no {role} method, which the cache "
                             "table sets it against")
        return of[0]

    return m, refs, first(declared.DISPLACED), first(declared.BASELINE)


def _json(s: Any) -> dict[str, Any]:
    try:
        v = json.loads(s) if isinstance(s, str) and s else {}
    except json.JSONDecodeError:
        return {}
    return v if isinstance(v, dict) else {}


def ray_order(rayset_params: Any) -> str:
    """The order of a row's rays: its own ``order`` or its primary rays' ``order``."""
    p = _json(rayset_params)
    prim = p.get("primary") if isinstance(p.get("primary"), dict) else {}
    return str(p.get("order", prim.get("order", "given")))


def rays_label(rayset: str, rayset_params: Any) -> str:
    """The ray set without its order, so that the orders of one set line up."""
    p = _json(rayset_params)
    p.pop("order", None)
    p.pop("order_seed", None)
    prim = p.get("primary")
    if isinstance(prim, dict):
        prim = {k: v for k, v in prim.items() if k not in ("order", "order_seed")}
        p["primary"] = prim
    size = p.get("primary", p)
    if isinstance(size, dict) and {"width", "height"} <= set(size):
        return f"{rayset} {size['width']}x{size['height']}"
    return rayset


def cache_start(params: Any) -> str:
    """``kept`` when the row's cache was kept across traces (steady state), else ``cold``."""
    return "kept" if _json(params).get("keep") else "cold"


def budget_of(params: Any) -> tuple[float, str]:
    """(sort key, label) of a cache row's budget: a fraction as a percentage, else MB."""
    p = _json(params)
    if p.get("budget_fraction") is not None:
        f = float(p["budget_fraction"])
        return f, f"{100 * f:g} %"
    mb = float(p.get("budget_mb", 64.0))
    return 1e6 + mb, f"{mb:g} MB"


def cache_frame(df: pd.DataFrame) -> pd.DataFrame:
    """The ok rows of the cache method and its references, with order, rays, budget and
    cache columns."""
    sub = subject()
    if df.empty or "method" not in df.columns or sub is None:
        return pd.DataFrame()
    cm, refs = sub[0], sub[1]
    ok = df[(df["status"] == "ok") & df["method"].isin((cm, *refs))].copy()
    if ok.empty or not (ok["method"] == cm).any():
        return pd.DataFrame()
    ok["order"] = [ray_order(p) for p in ok["rayset_params"]]
    ok["rays"] = [rays_label(r, p) for r, p in zip(ok["rayset"], ok["rayset_params"],
                                                    strict=True)]
    ok["N"] = pd.to_numeric(ok["knob_value"], errors="coerce")
    ok["mrays"] = pd.to_numeric(ok["mrays_per_s"], errors="coerce")
    b = [budget_of(p) if m == cm else (math.nan, "") for m, p in
         zip(ok["method"], ok["params"], strict=True)]
    ok["budget_key"] = [k for k, _ in b]
    ok["budget"] = [lab for _, lab in b]
    ok["start"] = [cache_start(p) if m == cm else "" for m, p in
                   zip(ok["method"], ok["params"], strict=True)]
    stats = [_json(s) for s in ok["stats"]] if "stats" in ok.columns else [{}] * len(ok)
    for k in ("tessellations", "evictions", "peak_bytes", "tess_share", "tess_ns_per_tri"):
        ok[k] = [s.get(k, math.nan) for s in stats]
    # The price of a miss is undefined where a trace tessellated nothing (the stat is 0 then).
    ok["tess_ns_per_tri"] = ok["tess_ns_per_tri"].where(
        pd.to_numeric(ok["tessellations"], errors="coerce") > 0)
    n = pd.to_numeric(ok["n_rays"], errors="coerce")
    nan = pd.Series(math.nan, index=ok.index)
    tess = pd.to_numeric(ok.get("mean_tessellated", nan), errors="coerce")
    faces = pd.to_numeric(ok.get("mean_faces", nan), errors="coerce")
    ok["hit_rate"] = 1 - tess / faces
    ok["tess_per_1k"] = 1000 * tess
    ok["evict_per_1k"] = 1000 * pd.to_numeric(ok["evictions"], errors="coerce") / n
    return ok


def _fmt(v: Any, spec: str) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return "-"
    return "-" if math.isnan(f) else format(f, spec)


def below_reference(ok: pd.DataFrame, cm: str, disp: str) -> list[dict[str, Any]]:
    """Every configuration of the cache method ``cm`` slower than ``disp`` on the same scene,
    N, rays and threads."""
    out = []
    cache = ok[ok["method"] == cm]
    key = ["scene_label", "N", "rays", "order", "threads"]
    ref = ok[ok["method"] == disp].groupby(key)["mrays"].median()
    for _, r in cache.iterrows():
        k = tuple(r[c] for c in key)
        if k in ref.index and r["mrays"] < ref[k]:
            out.append({**{c: r[c] for c in key}, "budget": r["budget"], "start": r["start"],
                        "ratio": r["mrays"] / ref[k]})
    return out


def _warm_full(cache_rows: pd.DataFrame) -> pd.Series:
    """Median Mrays/s per ray order of the kept cache holding every face (budget 100 %)."""
    w = cache_rows[(cache_rows["start"] == "kept") & (cache_rows["budget_key"] == 1.0)]
    return w.groupby("order")["mrays"].median()


def anchor_rows(ok: pd.DataFrame, cm: str, disp: str, base: str) -> list[dict[str, Any]]:
    """The warm cache holding every face (kept, 100 %) beside ``base`` and ``disp`` on the
    same scene, N, rays, order and threads: issue 27's anchor (within 10 % of ``base``).
    Keys ``subject`` (the cache method), ``baseline`` and ``displaced`` hold their Mrays/s."""
    out = []
    key = ["scene_label", "N", "rays", "order", "threads"]
    med = ok[ok["method"].isin((base, disp))].groupby(["method", *key])["mrays"].median()
    warm = ok[(ok["method"] == cm) & (ok["start"] == "kept") & (ok["budget_key"] == 1.0)]
    for k, g in warm.groupby(key, sort=True):
        p = med.get((base, *k), math.nan)
        out.append({**dict(zip(key, k, strict=True)), "subject": g["mrays"].median(),
                    "baseline": p, "displaced": med.get((disp, *k), math.nan)})
    return out


def anchor_section(ok: pd.DataFrame, cm: str, disp: str, base: str) -> list[str]:
    """Markdown: the anchor rows, and the small cache (kept, tiles, 25 %) against the warm
    unlimited one, beside Benthin et al. 2015's 91 %."""
    rows = anchor_rows(ok, cm, disp, base)
    lines = [f"## Anchor: the warm cache holding every face against {base}", ""]
    if not rows:
        return lines + [f"No kept 100 % cache rows yet (the `{cm}` suite's anchor sweep).", ""]
    lines += [f"| scene | N | rays | order | threads | {base} Mrays/s | {disp} | "
              f"{cm} (warm, everything cached) | {cm} / {base} |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene_label']} | {r['N']:g} | {r['rays']} | {r['order']} | "
                     f"{r['threads']} | {_fmt(r['baseline'], '.3f')} | "
                     f"{_fmt(r['displaced'], '.3f')} | {_fmt(r['subject'], '.3f')} | "
                     f"{_fmt(r['subject'] / r['baseline'], '.2f')} |")
    c = ok[(ok["method"] == cm) & (ok["start"] == "kept") & (ok["order"] == "tiles")]
    small = []
    for (sc, N, rays, th), g in c.groupby(["scene_label", "N", "rays", "threads"], sort=True):
        full = g[g["budget_key"] == 1.0]["mrays"].median()
        quarter = g[g["budget_key"] == 0.25]["mrays"].median()
        if not (math.isnan(full) or math.isnan(quarter)):
            small.append(f"- {sc}, N = {N:g}, {rays}, {th} thread(s): 25 % kept, tiles = "
                         f"{quarter / full:.2f} x the warm unlimited cache")
    lines += ["", "A small cache (kept, tile order, 25 % of the whole tessellation) against the "
              "warm unlimited cache (Benthin et al. 2015: at least 0.91 with a 60 MB cache):", ""]
    lines += small or ["- no kept 25 % and 100 % tile-order rows on the same rays yet"]
    return lines + [""]


def cache_table(df: pd.DataFrame) -> str:
    """Markdown: one section per (scene, N, rays, threads); budgets x orders as rows."""
    ok = cache_frame(df)
    lines = ["# Geometry cache: budget x ray order", ""]
    sub = subject()
    if ok.empty or sub is None:
        cm = sub[0] if sub is not None else "geometry-cache"
        return "\n".join(lines + [f"No `{cm}` rows yet: run `dispbench bench --suite {cm}` "
                                  "(or `make bench`, whose default suite holds a slice).", ""])
    cm, refs, disp, base = sub
    lines += [
        f"`{cm}` tessellates a face on the first ray that reaches its shell box and keeps it "
        "in an LRU cache of whole faces bounded by the budget (a percentage of the whole "
        "tessellation's bytes, or MB); every trace starts with an empty cache. Hit rate = "
        "1 - tessellations / faces reached; tessellations and evictions per 1,000 rays; "
        "peak bytes are the arena's accounting (never above the budget); tess share is the "
        "fraction of trace time spent tessellating. Start `kept`: the cache is carried from one "
        "trace to the next (`keep = true`), so the timed traces start from the warm-up's "
        "cache (a renderer's next frame). The reference methods trace the same rays "
        f"(Mrays/s, median of the repeats). x {base}: against `{base}` on the same rays; "
        "x warm 100 %: against the cache holding every face, kept across traces, on the same "
        "rays (the unlimited cache at steady state; Benthin et al. 2015 reached 91 % of it "
        "with a 60 MB cache); tess ns / tri: tessellation and BVH build time per "
        "micro-triangle tessellated, the price of every miss.", ""]
    lines += anchor_section(ok, cm, disp, base)
    for (sc, N, rays, th), g in ok.groupby(["scene_label", "N", "rays", "threads"], sort=True):
        c = g[g["method"] == cm]
        if c.empty:
            continue
        lines += [f"## {sc}, N = {N:g}, {rays}, {th} thread(s)", "",
                  "| budget | start | order | hit rate | tess / 1k rays | evictions / 1k rays | "
                  f"Mrays/s | x {disp} | peak bytes | tess share | x {base} | x warm 100 % | "
                  "tess ns / tri |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        displaced = g[g["method"] == disp].groupby("order")["mrays"].median()
        baseline = g[g["method"] == base].groupby("order")["mrays"].median()
        warm = _warm_full(c)
        for _, r in c.sort_values(["start", "budget_key", "order"]).iterrows():
            d = displaced.get(r["order"], math.nan)
            lines.append(
                f"| {r['budget']} | {r['start']} | {r['order']} | {_fmt(r['hit_rate'], '.4f')} | "
                f"{_fmt(r['tess_per_1k'], '.1f')} | {_fmt(r['evict_per_1k'], '.1f')} | "
                f"{_fmt(r['mrays'], '.3f')} | {_fmt(r['mrays'] / d, '.2f')} | "
                f"{_fmt(r['peak_bytes'], '.0f')} | {_fmt(r['tess_share'], '.2f')} | "
                f"{_fmt(r['mrays'] / baseline.get(r['order'], math.nan), '.2f')} | "
                f"{_fmt(r['mrays'] / warm.get(r['order'], math.nan), '.2f')} | "
                f"{_fmt(r['tess_ns_per_tri'], '.0f')} |")
        refs = [f"{m} {o}: {_fmt(v, '.3f')}" for (m, o), v in
                g[g["method"].isin(refs)].groupby(["method", "order"])["mrays"]
                .median().items()]
        if refs:
            lines += ["", "References (Mrays/s): " + "; ".join(refs) + "."]
        lines.append("")
    slow = below_reference(ok, cm, disp)
    lines += [f"## Where the cache falls below {disp}", ""]
    if not slow:
        lines.append(f"Nowhere in these rows: `{cm}` is at least as fast as `{disp}` at every "
                     "budget and order measured.")
    else:
        for s in slow:
            lines.append(f"- {s['scene_label']}, N = {s['N']:g}, {s['rays']}, {s['order']}, "
                         f"budget {s['budget']} ({s['start']}), {s['threads']} thread(s): "
                         f"{s['ratio']:.2f} x {disp}")
    lines.append("")
    return "\n".join(lines)
