"""Short human labels of what a results row measured: its scene, ray set, machine, code and
result set.

Every table, sentence, console summary, progress bar and figure names a scene by one of
these labels, and groups rows by the full identity behind it (registry name, parameters and
content key ``scene_key``), never by the registry name alone. Labels are short (at most
``MAX_LABEL`` characters where that is possible) and unique per identity within one frame:
two identities that would get the same short label are told apart by a short hash.

- a mesh scene: its file stem (``torus``); a short hash breaks ties (``torus #1a2b``);
- a built-in scene: ``icosphere`` or ``icosphere(subdivisions=2)``;
- a ray set: ``primary 96x96``, ``random n=4096``, ``shadow of primary 64x64``, the full
  parameters where the short form would be ambiguous;
- a result set (one machine and one commit): ``vm, git ca77cdf20448`` (``dirty`` appended).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import PurePath
from typing import Any

import pandas as pd

# set_slug and short_hash live with the results files they name (results.py), so that
# results.py needs nothing from here; callers keep using labels.set_slug.
from .results import SET_COLUMNS, short_hash
from .results import set_slug as set_slug

# Titles, legends and progress bars stay readable at this many characters.
MAX_LABEL = 30


def _params(p: Any) -> dict[str, Any]:
    if isinstance(p, Mapping):
        return dict(p)
    if not isinstance(p, str) or not p.strip():
        return {}
    try:
        v = json.loads(p)
    except json.JSONDecodeError:
        return {}
    return v if isinstance(v, dict) else {}


def _value(v: Any) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True, separators=(",", ":"))
    return str(v)


def clip(text: str, limit: int = MAX_LABEL) -> str:
    """``text`` cut to ``limit`` characters, ending in an ellipsis when cut."""
    return text if len(text) <= limit else text[: limit - 1].rstrip(" ,(") + "…"


def scene_label(name: str, params: Any = None) -> str:
    """The short label of a scene: a mesh file's stem, or ``name(k=v, ...)`` for a built-in
    scene with parameters (cut to MAX_LABEL characters; ties are broken by
    ``unique_labels``, not here)."""
    p = _params(params)
    path = p.get("path")
    if name == "mesh" and isinstance(path, str) and path:
        stem = PurePath(path).stem or PurePath(path).name or "mesh"
        return clip(stem)
    if not p:
        return name
    inner = ", ".join(f"{k}={_value(v)}" for k, v in sorted(p.items()))
    return clip(f"{name}({inner})")


def _size(q: Mapping[str, Any]) -> str:
    if {"width", "height"} <= set(q):
        return f"{_value(q['width'])}x{_value(q['height'])}"
    if "count" in q:
        return f"n={_value(q['count'])}"
    if "per_point" in q:
        return f"{_value(q['per_point'])}/pt"
    return ""


def rayset_short_label(name: str, params: Any = None) -> str:
    """A ray set by name and size only: ``primary 96x96``, ``random n=4096``, ``shadow of
    primary 64x64``."""
    p = _params(params)
    text = " ".join(x for x in (name, _size(p)) if x)
    for k, v in sorted(p.items()):
        if isinstance(v, dict):
            text += " of " + " ".join(x for x in (k, _size(v)) if x)
    return text


def rayset_full_label(name: str, params: Any = None) -> str:
    """A ray set with every parameter: ``random count=4096 seed=1``, ``shadow offset=0.002 of
    primary 64x64``."""
    p = _params(params)

    def flat(q: Mapping[str, Any]) -> str:
        rest = dict(q)
        head = []
        if {"width", "height"} <= set(q):
            head.append(f"{_value(q['width'])}x{_value(q['height'])}")
            rest = {k: v for k, v in q.items() if k not in ("width", "height")}
        return " ".join([*head, *(f"{k}={_value(v)}" for k, v in sorted(rest.items())
                                  if not isinstance(v, dict))])

    text = " ".join(x for x in (name, flat(p)) if x)
    for k, v in sorted(p.items()):
        if isinstance(v, dict):
            text += f" of {k} {flat(v)}".rstrip()
    return text


def unique_labels(identities: Sequence[tuple[Any, ...]],
                  candidates: Sequence[Any]) -> dict[tuple[Any, ...], str]:
    """A label per distinct identity, unique among them: the first candidate labeller whose
    labels do not collide for an identity, else the last one with a short hash of the
    identity appended (more digits until unique). ``candidates`` are functions of one
    identity tuple, shortest first."""
    ids = list(dict.fromkeys(identities))
    out: dict[tuple[Any, ...], str] = {}
    pending = ids
    for fn in candidates:
        labels = {i: fn(i) for i in pending}
        counts: dict[str, int] = {}
        for lab in labels.values():
            counts[lab] = counts.get(lab, 0) + 1
        taken = set(out.values())
        nxt = []
        for i in pending:
            if counts[labels[i]] == 1 and labels[i] not in taken:
                out[i] = labels[i]
            else:
                nxt.append(i)
        pending = nxt
        if not pending:
            return out
    last = candidates[-1]
    for n in range(4, 41, 2):
        labels = {i: f"{clip(last(i), MAX_LABEL - n - 2)} #{short_hash(*i, n=n)}"
                  for i in pending}
        if len(set(labels.values())) == len(labels) and not set(labels.values()) & set(
                out.values()):
            out.update(labels)
            return out
    raise AssertionError("sha1 prefixes of 40 digits collided")  # pragma: no cover


def scene_identities(df: pd.DataFrame) -> list[tuple[str, str, str]]:
    """(scene, canonical params, scene_key) of each row. A row without a content key (a run
    that failed before loading its scene) takes the key of the rows with the same name and
    parameters when they all share one, so that a failure sits in its scene's group."""
    names = _col(df, "scene")
    params = [_canon(p) for p in _col(df, "scene_params")]
    keys = _col(df, "scene_key")
    known: dict[tuple[str, str], set[str]] = {}
    for n, p, k in zip(names, params, keys, strict=True):
        if k:
            known.setdefault((n, p), set()).add(k)
    out = []
    for n, p, k in zip(names, params, keys, strict=True):
        if not k and len(known.get((n, p), ())) == 1:
            k = next(iter(known[(n, p)]))
        out.append((n, p, k))
    return out


def _canon(p: Any) -> str:
    d = _params(p)
    return json.dumps(d, sort_keys=True, separators=(",", ":")) if d else ""


def _col(df: pd.DataFrame, name: str) -> list[str]:
    if name not in df.columns:
        return [""] * len(df)
    return ["" if pd.isna(v) else str(v) for v in df[name]]


def scene_labels(df: pd.DataFrame) -> list[str]:
    """The ``scene_label`` of every row of ``df``: short, and one per full scene identity."""
    ids = scene_identities(df)
    table = unique_labels(ids, [lambda i: scene_label(i[0], i[1])])
    return [table[i] for i in ids]


def rayset_labels(df: pd.DataFrame) -> list[str]:
    """The ``rayset_label`` of every row: the short form where it names one ray set, the full
    parameters where two would share it."""
    ids = [(r, _canon(p)) for r, p in zip(_col(df, "rayset"), _col(df, "rayset_params"),
                                          strict=True)]
    table = unique_labels(ids, [lambda i: rayset_short_label(*i),
                                lambda i: rayset_full_label(*i)])
    return [table[i] for i in ids]


def set_label(key: Sequence[str]) -> str:
    """``vm (Intel Xeon), git ca77cdf20448``, ``dirty`` appended for a dirty tree."""
    host, cpu, sha, dirty = (list(key) + ["", "", "", ""])[:4]
    dirty_s = " (dirty)" if dirty == "true" else ""
    cpu_s = f" ({cpu})" if cpu else ""
    return f"{host or '?'}{cpu_s}, git {sha or '?'}{dirty_s}"


def set_labels(df: pd.DataFrame) -> list[str]:
    """The ``set_label`` of every row."""
    return [set_label(k) for k in set_keys(df)]


def set_keys(df: pd.DataFrame) -> list[tuple[str, ...]]:
    """The result set (``results.set_key``) of every row of ``df``."""
    cols = [_col(df, c) for c in SET_COLUMNS]
    return [tuple(x) for x in zip(*cols, strict=True)] if len(df) else []


def describe(values: Iterable[str], limit: int = 12) -> str:
    """``a, b, c`` (at most ``limit`` values, then ``and k more``)."""
    vals = sorted(set(values))
    head = ", ".join(vals[:limit])
    return head + (f" and {len(vals) - limit} more" if len(vals) > limit else "")
