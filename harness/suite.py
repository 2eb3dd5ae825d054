"""Benchmark suites: small declarative TOML files expanded into independent run jobs.

A suite holds ``[defaults]`` (repeats, warm-up, time limit, ray-set parameters, reference)
and one or more ``[[sweep]]`` tables, each a cartesian product of methods x knob values x
scenes x ray sets x thread counts. ``harness/suites/*.toml`` are the built-in suites; any
other path to a ``.toml`` file works too.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ..datasets.validation import MAX_LEVEL
from ..methods.level import PER_FACE, check_level
from .suite_checks import check_sweep, read_suite_text

# Ray sets generated from the reference primary hits: they carry the primary set's parameters.
DERIVED = ("shadow", "ao", "bounce")

_DEFAULTS: dict[str, Any] = {
    "repeats": 5,
    "warmup": 1,
    "time_limit_s": 300.0,
    "reference_time_limit_s": 1800.0,
    # Address-space cap of each worker in GB (0 = none): an allocation beyond it raises
    # MemoryError, so the run becomes an "out of memory" row instead of swapping or waking
    # the kernel's OOM killer on a shared machine.
    "memory_limit_gb": 0,
    # Non-analytic scenes: `direct` at `factor` x the largest numeric N swept on the scene,
    # capped (direct holds no micro-geometry, so any N fits; the cap bounds its time).
    "reference": {"method": "direct", "factor": 4, "cap": 1024},
    "rays": {
        "primary": {"width": 64, "height": 64},
        "random": {"count": 4096, "seed": 1},
        "inside": {"count": 4096, "seed": 2},
        # Secondary rays start from the reference's primary hits, lifted by this fraction of
        # the scene size: more than the distance between the reference and the level-N
        # surfaces scored against it (bumpy: t error p99 of 1.5e-3 at N = 100), so that a
        # method is not scored on self-shadowing of its coarser surface.
        "shadow": {"offset": 2e-3},
        "ao": {"seed": 3, "offset": 2e-3},
        "bounce": {"seed": 5, "offset": 2e-3},
        "grazing": {"count": 4096, "seed": 4},
    },
}
_SWEEP_KEYS = {"methods", "scenes", "raysets", "threads", "N", "levels", "repeats", "warmup",
               "time_limit_s", "memory_limit_gb", "rays", "note", "params"}


@dataclass(frozen=True)
class Named:
    """A method, scene or ray set by registry name, with its parameters."""

    name: str
    params: dict[str, Any] = field(default_factory=dict)

    def label(self) -> str:
        """``name`` or ``name{k=v,...}``: short, stable, readable."""
        if not self.params:
            return self.name
        inner = ",".join(f"{k}={_short(v)}" for k, v in sorted(self.params.items()))
        return f"{self.name}{{{inner}}}"

    def json(self) -> str:
        """Canonical JSON of the parameters."""
        return canonical(self.params)


@dataclass
class Job:
    """One configuration: a method at one knob value on one scene, ray set and thread count."""

    method: Named
    knob_value: Any
    scene: Named
    rayset: Named
    threads: int
    repeats: int
    warmup: int
    time_limit_s: float
    reference: dict[str, Any]
    knob: str = "N"
    memory_limit_gb: float = 0.0

    @property
    def params(self) -> dict[str, Any]:
        """The full method parameters: knob, threads and the extra ones."""
        return {**self.method.params, self.knob: self.knob_value, "threads": self.threads}

    @property
    def run_key(self) -> str:
        """Stable key of the run's identity (not of how it is timed)."""
        ident = {
            "method": self.method.name, "knob_value": self.knob_value,
            "method_params": self.method.params, "threads": self.threads,
            "scene": self.scene.name, "scene_params": self.scene.params,
            "rayset": self.rayset.name, "rayset_params": self.rayset.params,
        }
        return hashlib.sha1(canonical(ident).encode()).hexdigest()[:16]

    def label(self) -> str:
        """One short line naming the configuration (for progress bars and logs): the scene
        and ray set by their short labels (harness/labels.py)."""
        from .labels import rayset_short_label, scene_label

        return (f"{self.method.label()} {self.knob}={self.knob_value} "
                f"{scene_label(self.scene.name, self.scene.params)} "
                f"{rayset_short_label(self.rayset.name, self.rayset.params)} t{self.threads}")


@dataclass
class Suite:
    """A parsed suite: its name, description and expanded jobs."""

    name: str
    description: str
    jobs: list[Job]
    path: str
    builtin: bool = False
    # Benchmark tools (modules of harness/tools with a main(argv) taking --out) run after the
    # suite's jobs, each writing <results>/<tool>.md (top-level ``tools = [...]``).
    tools: list[str] = field(default_factory=list)


def canonical(obj: Any) -> str:
    """Sorted, compact JSON: the form hashed into keys."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_jsonable)


def _jsonable(o: Any) -> Any:
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON-serialisable: {o!r}")


def _short(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v, separators=(",", ":"))


def builtin_suites() -> list[str]:
    """Names of the suites shipped in ``harness/suites``."""
    d = resources.files(__package__) / "suites"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def is_builtin(name_or_path: str) -> bool:
    """Whether ``name_or_path`` names a built-in suite (not a path to a file)."""
    p = Path(str(name_or_path))
    return p.suffix != ".toml" and not p.exists() and str(name_or_path) in builtin_suites()


# Where a suite that is not built in writes by default: a folder of its own, never the
# committed results/.
USER_RESULTS = Path("dispbench-results")


def default_results_dir(suite: str | Suite) -> Path:
    """``results`` for a built-in suite; ``dispbench-results/<stem>`` for a suite file or a
    suite given as a table (never into the committed results/)."""
    if isinstance(suite, Suite):
        return Path("results") if suite.builtin else USER_RESULTS / suite.name
    return Path("results") if is_builtin(suite) else USER_RESULTS / Path(str(suite)).stem


def suite_path(name_or_path: str) -> Path:
    """The TOML file of a built-in suite name, or the given path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ValueError(f"suite: no such file {name_or_path!r}")
        return p
    f = resources.files(__package__) / "suites" / f"{name_or_path}.toml"
    if not f.is_file():
        raise ValueError(
            f"suite: unknown suite {name_or_path!r}; built-in: {', '.join(builtin_suites())}"
        )
    return Path(str(f))


def _named(kind: str, item: Any) -> Named:
    if isinstance(item, str):
        return Named(item)
    if isinstance(item, dict) and isinstance(item.get("name"), str):
        extra = set(item) - {"name", "params"}
        if extra:
            raise ValueError(f"{kind}: unknown key(s) {sorted(extra)} in {item!r}")
        params = item.get("params", {})
        if not isinstance(params, dict):
            raise ValueError(f"{kind}: params must be a table, got {params!r}")
        return Named(item["name"], dict(params))
    raise ValueError(f"{kind}: expected a name or a table with 'name', got {item!r}")


def _sweep_params(params: Any, i: int, *groups: list[Named]) -> list[list[Named]]:
    """A sweep's ``[sweep.params.NAME]`` tables merged under the parameters of the methods,
    scenes and ray sets called NAME (their own inline ``params`` win)."""
    if not isinstance(params, dict):
        raise ValueError(f"sweep {i}: params must be a table of [sweep.params.NAME] tables")
    names = {n.name for g in groups for n in g}
    for k, v in params.items():
        if not isinstance(v, dict):
            raise ValueError(f"sweep {i}: params.{k} must be a table ([sweep.params.{k}]) of "
                             "the parameters of the method, scene or ray set named so")
        if k not in names:
            raise ValueError(f"sweep {i}: params.{k} names no method, scene or ray set of the "
                             f"sweep (they are {sorted(names)})")
    return [[Named(n.name, {**params.get(n.name, {}), **n.params}) for n in g] for g in groups]


def _list(sweep: dict[str, Any], key: str, i: int) -> list[Any]:
    v = sweep.get(key)
    if not isinstance(v, list) or not v:
        raise ValueError(f"sweep {i}: '{key}' must be a non-empty list, got {v!r}")
    return v


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _table(where: str, v: Any) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise ValueError(f"{where}: must be a table, got {v!r}")
    return v


def _check_run_settings(where: str, cfg: dict[str, Any]) -> None:
    """Timing and resource settings of ``[defaults]`` or one ``[[sweep]]``, where present."""
    from ..datasets.validation import check_int, check_number

    for key, lo in (("repeats", 1), ("warmup", 0)):
        if key in cfg:
            check_int(f"{where}{key}", cfg[key], lo, 10**6)
    for key in ("time_limit_s", "reference_time_limit_s"):
        if key in cfg:
            check_number(f"{where}{key}", cfg[key], positive=True)
    if "memory_limit_gb" in cfg:
        gb = check_number(f"{where}memory_limit_gb", cfg["memory_limit_gb"])
        if gb < 0:
            raise ValueError(f"{where}memory_limit_gb: must be >= 0 (0 = no limit), got {gb}")
    if "rays" in cfg:
        for name, params in _table(f"{where}rays", cfg["rays"]).items():
            _table(f"{where}rays.{name}", params)
    if "reference" in cfg:
        _table(f"{where}reference", cfg["reference"])


def _check_knob_value(i: int, knob: str, lv: Any) -> None:
    """A sweep's knob value: one level (methods/level.py, the one check) or ``"per-face"``;
    one level per face is the scene's, so a suite names it and gives no array."""
    try:
        if isinstance(lv, list):
            raise ValueError("a list")
        check_level(lv, name=knob, named=(PER_FACE,))
    except ValueError:
        raise ValueError(f"sweep {i}: {knob} values must be integers in [1, {MAX_LEVEL}] or "
                         f"'{PER_FACE}', got {lv!r}") from None


def knob_of(method: str) -> str:
    """The knob name of a registered method (ValueError listing the known names otherwise)."""
    from ..methods import registry

    return registry.get(method).knob


def load_suite(name_or_path: str | dict[str, Any], name: str | None = None) -> Suite:
    """Parse a suite (a built-in name, a path to a ``.toml`` file, or the parsed table
    itself) and expand it into jobs (duplicates removed, order kept). A table's suite is
    called ``name`` (default ``suite-<hash of the table>``)."""
    if isinstance(name_or_path, dict):
        data = name_or_path
        stem = name or f"suite-{hashlib.sha1(canonical(data).encode()).hexdigest()[:8]}"
        return _expand(data, Path(f"{stem}.toml"), builtin=False)
    path = suite_path(name_or_path)
    try:
        data = tomllib.loads(read_suite_text(path))
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"suite {path}: {e}") from None
    except UnicodeDecodeError:
        raise ValueError(f"suite {path}: not a UTF-8 text file") from None
    return _expand(data, path, builtin=is_builtin(str(name_or_path)))


def _expand(data: dict[str, Any], path: Path, builtin: bool) -> Suite:
    unknown = set(data) - {"description", "defaults", "sweep", "scene_reference", "tools"}
    if unknown:
        raise ValueError(f"suite {path}: unknown top-level key(s) {sorted(unknown)}")
    if not isinstance(data.get("description", ""), str):
        raise ValueError(f"description: must be a string, got {data['description']!r}")
    user_defaults = _table("defaults", data.get("defaults", {}))
    bad_defaults = set(user_defaults) - set(_DEFAULTS)
    if bad_defaults:
        raise ValueError(f"defaults: unknown key(s) {sorted(bad_defaults)}; "
                         f"known: {sorted(_DEFAULTS)}")
    _check_run_settings("defaults.", user_defaults)
    defaults = _merge(_DEFAULTS, user_defaults)
    sweeps = data.get("sweep", [])
    if not sweeps:
        raise ValueError(f"suite {path}: no [[sweep]] tables")
    if not isinstance(sweeps, list):
        raise ValueError(f"sweep: must be an array of tables ([[sweep]]), got {sweeps!r}")
    for i, sw in enumerate(sweeps):
        _table(f"sweep {i}", sw)
    per_scene_ref: dict[str, dict[str, Any]] = _table("scene_reference",
                                                      data.get("scene_reference", {}))
    for name, ref in per_scene_ref.items():
        _table(f"scene_reference.{name}", ref)

    jobs: list[Job] = []
    for i, sw in enumerate(sweeps):
        bad = set(sw) - _SWEEP_KEYS
        if bad:
            raise ValueError(f"sweep {i}: unknown key(s) {sorted(bad)}")
        _check_run_settings(f"sweep {i}: ", sw)
        cfg = _merge(defaults, {k: sw[k] for k in ("repeats", "warmup", "time_limit_s",
                                                   "memory_limit_gb", "rays") if k in sw})
        methods = [_named("method", m) for m in _list(sw, "methods", i)]
        scenes = [_named("scene", s) for s in _list(sw, "scenes", i)]
        raysets = [_named("rayset", r) for r in _list(sw, "raysets", i)]
        methods, scenes, raysets = _sweep_params(sw.get("params", {}), i, methods, scenes,
                                                 raysets)
        check_sweep(i, methods, scenes, raysets, cfg["rays"])
        threads = _list(sw, "threads", i)
        for th in threads:
            if isinstance(th, bool) or not isinstance(th, int) or th < 1:
                raise ValueError(f"sweep {i}: threads must be integers >= 1, got {th!r}")
        for sc in scenes:
            for rs in raysets:
                rs_params = {**cfg["rays"].get(rs.name, {}), **rs.params}
                if rs.name in DERIVED and "primary" not in rs_params:
                    rs_params["primary"] = dict(cfg["rays"]["primary"])
                rs_full = Named(rs.name, rs_params)
                for m in methods:
                    knob = knob_of(m.name)
                    levels = sw.get(knob, sw.get("levels"))
                    if not isinstance(levels, list) or not levels:
                        raise ValueError(f"sweep {i}: needs a non-empty '{knob}' list")
                    for lv in levels:
                        _check_knob_value(i, knob, lv)
                        for th in threads:
                            jobs.append(Job(m, lv, sc, rs_full, th, int(cfg["repeats"]),
                                            int(cfg["warmup"]), float(cfg["time_limit_s"]),
                                            {}, knob, float(cfg["memory_limit_gb"])))
    # One reference per scene: analytic when the scene has one (decided in the worker),
    # otherwise the suite's numeric reference at `factor` x the largest N swept there.
    for j in jobs:
        j.reference = reference_config(jobs, j.scene, defaults, per_scene_ref)
    seen: set[str] = set()
    unique = [j for j in jobs if not (j.run_key in seen or seen.add(j.run_key))]
    return Suite(path.stem, str(data.get("description", "")), unique, str(path), builtin,
                 _tools(data.get("tools", [])))


def _tools(tools: Any) -> list[str]:
    """The suite's ``tools``: names of modules in harness/tools that exist."""
    if not isinstance(tools, list) or not all(isinstance(t, str) for t in tools):
        raise ValueError(f"tools: must be a list of tool names, got {tools!r}")
    here = resources.files(__package__) / "tools"
    for t in tools:
        if not t.isidentifier() or not (here / f"{t}.py").is_file():
            raise ValueError(f"tools: no tool {t!r} in harness/tools")
    return list(tools)


def reference_config(jobs: list[Job], scene: Named, defaults: dict[str, Any],
                     per_scene: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The numeric reference for ``scene`` over the whole (unfiltered) suite."""
    ref = _merge(defaults["reference"], per_scene.get(scene.name, {}))
    ref["time_limit_s"] = float(defaults["reference_time_limit_s"])
    if "N" in ref:
        return ref
    levels = [j.knob_value for j in jobs if j.scene == scene]
    numeric = [lv for lv in levels if lv != PER_FACE]
    if numeric:
        ref["N"] = int(min(ref["cap"], ref["factor"] * max(numeric)))
    else:
        ref["N"] = PER_FACE
    return ref
