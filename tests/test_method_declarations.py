"""What each method declares for the harness (``Method.plot_style``, ``work_counters``,
``crossover_role``, ``references``, ``leak_benchmark``, ``bytes_per_micro_triangle``;
harness/declared.py): valid on every registered method, defaults for a plug-in declaring
none, a declaring plug-in in every list the tables, plots and leak benchmark read, and no
built-in method named in the harness outside an explicit list of allowed places."""

from __future__ import annotations

import re
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
import pytest

from dispbench.harness import declared, leaks, tables
from dispbench.harness.figures import plot_cells_nodes
from dispbench.harness.figures.style import auto_style, method_style
from dispbench.methods import registry
from dispbench.methods.base import BuildStats, Hits, Method

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", registry.names())
def test_every_registered_method_declares_valid_values(name: str) -> None:
    cls = registry.get(name)
    declared.check_declared(cls)
    st = method_style(name)
    assert {"color", "marker"} <= set(st) and set(st) <= declared.STYLE_KEYS


def test_the_builtin_roles_are_the_ones_the_tables_had() -> None:
    # The lists the harness named before the methods declared them (tables.py's
    # CROSSOVER_METHODS, leaks.py's METHODS, plot_cells_nodes' WORK, tables_cache's
    # REFERENCES, units' pretess model): the committed tables stay as they were.
    assert declared.displaced_methods() == ["direct", "hier", "hierstore", "march"]
    assert declared.baselines()[0] == "pretess"
    assert {"embree", "embreegrid"} <= set(declared.baselines())
    assert declared.reference_pair() == ("direct", "pretess")
    assert set(leaks.default_methods()) == {"direct", "hier", "hierstore", "pretess", "march",
                                            "embree", "embreegrid"}
    assert plot_cells_nodes.work_columns() == {
        "direct": ("mean_cells",), "hier": ("mean_cells", "mean_nodes", "mean_subs"),
        "march": ("mean_steps",)}
    assert declared.with_references() == ["cache"]
    assert registry.get("cache").references == ("direct", "pretess", "march")
    assert declared.memory_model() == ("pretess", 0.5 * 16 + 12 + 73)
    # Every built-in style is its own colour, and none is a plug-in's automatic colour.
    colours = [registry.get(m).plot_style["color"] for m in registry.BUILTIN
               if registry.get(m).plot_style]
    assert len(set(colours)) == len(colours) == 6
    assert not set(colours) & {auto_style(f"plugin{i}")["color"] for i in range(50)}


class _Plain(Method):
    """A plug-in declaring nothing for the harness."""

    name: ClassVar[str] = "plainplug"
    knob: ClassVar[str] = "N"
    description: ClassVar[str] = "test plug-in"
    params: ClassVar[dict[str, str]] = {"N": "level", "threads": "ignored"}

    def prepare(self, scene: Any) -> BuildStats:
        self.scene = scene
        return BuildStats()

    def _trace(self, rays: Any) -> Hits:
        # The declarations are what these tests read; a trace answers every ray with a miss.
        n = len(rays)
        return Hits(t=np.full(n, np.inf), prim=np.full(n, -1, np.int32),
                    bary=np.zeros((n, 2)), normal=np.zeros((n, 3)))

    def memory_bytes(self) -> int:
        return 0


class _Declaring(_Plain):
    """A plug-in declaring every attribute: a displaced-surface method with work counters."""

    name: ClassVar[str] = "declplug"
    plot_style: ClassVar[dict[str, Any]] = {"color": "#000000", "ls": "--"}
    work_counters: ClassVar[tuple[str, ...]] = ("probes", "tests")
    crossover_role: ClassVar[str | None] = "displaced"
    leak_benchmark: ClassVar[bool] = True


@pytest.fixture
def plugins() -> Iterator[None]:
    registry.register(_Plain)
    registry.register(_Declaring)
    try:
        yield
    finally:
        registry.unregister(_Plain.name)
        registry.unregister(_Declaring.name)


def _timed(method: str, n: int, median: float) -> dict[str, Any]:
    """An ok row on 10^4 rays with hits, its repeats within 5 % of the median."""
    return {"method": method, "knob_value": str(n), "status": "ok", "trace_s_median": median,
            "trace_s_min": median * 0.95, "trace_s_max": median * 1.05, "repeats": 5,
            "n_rays": 10_000, "n_common_hits": 5000, "scene": "s", "rayset": "primary",
            "threads": 1, "mrays_per_s": 0.01 / median, "mean_probes": 3.0, "mean_tests": 4.0}


def _frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    df = pd.DataFrame(rows)
    df["knob_value_num"] = pd.to_numeric(df["knob_value"], errors="coerce")
    df["scene_label"], df["rayset_label"], df["method_label"] = (
        df["scene"], df["rayset"], df["method"])
    return df


def test_a_plugin_declaring_nothing_gets_defaults(plugins: None) -> None:
    declared.check_declared(_Plain)
    assert method_style("plainplug") == auto_style("plainplug")
    assert "plainplug" not in declared.displaced_methods() + declared.baselines()
    assert "plainplug" not in leaks.default_methods()
    assert "plainplug" not in plot_cells_nodes.work_columns()
    assert "plainplug" not in declared.with_references()
    # Still in the tables that list every method with rows (speed: one column per method).
    rows = [_timed(m, n, t) for n in (16, 64) for m, t in (("plainplug", 1.0),
                                                           ("pretess", 2.0))]
    speed = tables.speed_table(tables.prepare_frame(
        pd.DataFrame(rows).astype(str)))
    assert "plainplug" in speed and "pretess" in speed


def test_a_declaring_plugin_appears_in_every_list(plugins: None) -> None:
    declared.check_declared(_Declaring)
    st = method_style("declplug")
    assert st["color"] == "#000000" and st["ls"] == "--"
    assert st["marker"] == auto_style("declplug")["marker"]  # keys left out: automatic
    assert "declplug" in declared.displaced_methods()
    assert "declplug" in leaks.default_methods()
    assert plot_cells_nodes.work_columns()["declplug"] == ("mean_probes", "mean_tests")
    rows = [r for n, td, tp in [(16, 1.0, 2.0), (64, 1.0, 4.0)]
            for r in (_timed("declplug", n, td), _timed("pretess", n, tp))]
    text = tables.crossover_table(_frame(rows))
    assert text.startswith("# Crossover: declplug vs pretess")
    (line,) = [ln for ln in text.splitlines() if ln.startswith("| declplug")]
    assert "N >= 16" in line and "N=64: 4" in line


@pytest.mark.parametrize("attr, value", [
    ("plot_style", {"colour": "red"}), ("plot_style", {"color": "not-a-colour"}),
    ("plot_style", {"marker": "not-a-marker"}), ("plot_style", {"alpha": 2.0}),
    ("work_counters", ["cells"]), ("crossover_role", "fast"), ("references", ("nosuch",)),
    ("references", ("direct", "march")), ("leak_benchmark", 1),
    ("bytes_per_micro_triangle", -3.0)])
def test_bad_declarations_are_refused_naming_the_attribute(attr: str, value: Any) -> None:
    bad = type("BadPlug", (_Plain,), {"name": "badplug", attr: value})
    with pytest.raises(ValueError, match=rf"badplug\.{attr}: "):
        declared.check_declared(bad)


def test_work_counters_are_among_the_counters_a_method_names() -> None:
    cls = registry.get("march")
    bad = type("BadMarch", (cls,), {"name": "badmarch", "work_counters": ("cells",)})
    with pytest.raises(ValueError, match=r"badmarch\.work_counters: names among"):
        declared.check_declared(bad)


# ---------------------------------------------------------------------------------------
# Where harness/ may still name a built-in method (``git grep -n -w <name> -- harness/``).
#
# Whole files, by reason:
ALLOWED_FILES: dict[str, str] = {
    "harness/figures/fig*.py": "the paper's own figures, which show named methods",
    "harness/suites/*.toml": "suite configurations: they choose what runs, like CLI defaults",
    "harness/tools/*.py": "one-off studies of named methods (pretess overhead, equal memory, "
                          "edit timing, Embree's leak) and their CLI defaults",
    "harness/testing.py": "the testing kit checks every method against direct, its reference",
    "harness/environment.py": "versions of the Embree libraries the native methods link",
    "harness/measure_bvh.py": "measures pretess's BVH bytes per triangle (a tool)",
}
# Single lines, as (path, name, a fragment of the line), by reason.
ALLOWED_LINES: list[tuple[str, str, str, str]] = [
    ("harness/cli.py", "direct", 'add_argument("--method", default="direct"', "CLI default"),
    ("harness/render_cli.py", "direct", 'add_argument("--method", default="direct"',
     "CLI default"),
    ("harness/suite.py", "direct", '"reference": {"method": "direct"',
     "suite default: the reference method"),
    ("harness/suite.py", "direct", "# Non-analytic scenes: `direct` at", "its comment"),
    ("harness/suite.py", "direct", "# capped (direct holds no micro-geometry", "its comment"),
    ("harness/references.py", "direct", "- otherwise **numeric**: ``direct``", "docstring"),
    ("harness/references.py", "direct", "capped at ``cap_per_face``. ``direct``", "docstring"),
    ("harness/api.py", "direct", "by registry name (``direct``, ...)", "docstring example"),
    ("harness/api.py", "pretess", "tessellator ``pretess`` traces", "docstring"),
    ("harness/api.py", "pretess", "from ..methods.pretess import _pretess",
     "db.tessellate returns pretess's tessellation"),
    ("harness/api.py", "pretess", "from ..methods.pretess.method import check_memory",
     "db.tessellate's memory guard"),
    ("harness/leaks.py", "pretess", "from ..methods.pretess import _pretess",
     "the vertices family's rays: pretess's welded tessellation (leaks._tessellator)"),
    ("harness/leaks.py", "pretess", "`pretess` is Embree (robust flag on)",
     "leaks.md's note on the baseline's measured misses"),
    ("harness/metrics.py", "direct", "(e.g. direct and pretess at one N)", "docstring"),
    ("harness/metrics.py", "pretess", "(e.g. direct and pretess at one N)", "docstring"),
    ("harness/results.py", "pretess", "# trace (pretess's double refinement", "comment"),
    ("harness/render.py", "direct", "(direct light", "the shading term, not the method"),
    ("harness/render.py", "direct", "direct, s1, k1 = _direct_light(", "the shading term"),
    ("harness/render.py", "direct", "(_AMBIENT * ambient + _DIFFUSE * direct)",
     "the shading term"),
    ("harness/figures/plots.py", "direct", "# One point per (method, N): direct's memory",
     "comment"),
    # Captions: figures/README.md quotes each plot's docstring under it, so these describe the
    # committed figures in their methods' names.
    ("harness/figures/plots.py", "direct", '"""Mean cells (direct) or steps (march)',
     "plot_cells_vs_n's caption"),
    ("harness/figures/plots.py", "march", '"""Mean cells (direct) or steps (march)',
     "the same caption"),
    ("harness/figures/plot_cells_nodes.py", "direct", "the flat walk's cells (direct), the march",
     "the figure's caption"),
    ("harness/figures/plot_cells_nodes.py", "march", "the flat walk's cells (direct), the march",
     "the same caption"),
    ("harness/figures/plot_cells_nodes.py", "hier", "the flat walk's cells (direct), the march",
     "the same caption"),
    ("harness/figures/plot_cells_nodes.py", "hier", "hier's total is what its traversal paid",
     "the same caption"),
    ("harness/figures/plot_cache.py", "direct", "kept across traces), with direct, pretess and",
     "the figure's caption"),
    ("harness/figures/plot_cache.py", "pretess", "kept across traces), with direct, pretess and",
     "the same caption"),
    ("harness/figures/plot_cache.py", "march", "kept across traces), with direct, pretess and",
     "the same caption"),
    ("harness/figures/plots.py", "direct", '["direct and pretess intersect the level-N',
     "caption of plot_error_vs_n: what each paper method's error is"),
    ("harness/figures/plots.py", "pretess", '["direct and pretess intersect the level-N',
     "the same caption"),
    ("harness/figures/plots.py", "march", '"so their lines coincide); march finds',
     "the same caption"),
    ("harness/figures/plots.py", "direct", "title. direct and pretess",
     "caption of plot_error_vs_memory"),
    ("harness/figures/plots.py", "pretess", "title. direct and pretess", "the same caption"),
    ("harness/figures/plots.py", "march", '"intersect the level-N micro-surface; march',
     "the same caption"),
    ("harness/figures/plots.py", "march", "\"(limit) surface. Against the analytic sphere march",
     "the same caption"),
    ("harness/figures/plots.py", "direct", '"the gap between the two surfaces. direct',
     "the same caption"),
    ("harness/figures/plots.py", "march", '"the gap between the two surfaces. direct',
     "the same caption"),
]
# "cache" is also the English word (render cache, the cache folder, functools.cache, the
# geometry cache): it counts as the method's name where quoted ("cache", 'cache', `cache`).
ENGLISH = {"cache": re.compile(r"[\"'`]cache[\"'`]")}
ALLOWED_CACHE_LINES: list[tuple[str, str, str]] = [
    ("harness/tables.py", 'TABLE_FILES = (', "the table's file name, results/tables/cache.md"),
    ("harness/tables.py", '"cache": cache_table(df)', "the same table name"),
    ("harness/runner.py", '"cache": str(Path(opts.cache_dir)', "a worker job's cache folder"),
    ("harness/worker.py", 'Path(job["cache"])', "the same cache folder"),
    ("harness/figures/plot_cache.py", "rows of the `cache` suite",
     "the caption names the suite (harness/suites/cache.toml)"),
]


def _grep(name: str) -> list[tuple[str, str]]:
    """(path, line) of every ``git grep -n -w name`` hit under harness/ outside the
    whole-file allowances."""
    excludes = [f":!{p}" for p in ALLOWED_FILES]
    out = subprocess.run(["git", "grep", "-n", "-w", name, "--", "harness/", *excludes],
                         cwd=ROOT, capture_output=True, text=True, check=False)
    if out.returncode not in (0, 1):
        raise RuntimeError(out.stderr)
    hits = []
    for ln in out.stdout.splitlines():
        path, _, rest = ln.partition(":")
        hits.append((path, rest.partition(":")[2]))
    return hits


def test_the_harness_names_no_builtin_method_outside_the_allowed_places() -> None:
    if not (ROOT / ".git").exists() or subprocess.run(
            ["git", "rev-parse"], cwd=ROOT, capture_output=True).returncode != 0:
        pytest.skip("not a git checkout (the wheel run): git grep reads the source tree")
    unexpected, used = [], set()
    for name in registry.BUILTIN:
        for path, line in _grep(name):
            if name in ENGLISH:
                if not ENGLISH[name].search(line):
                    continue
                ok = [i for i, (p, frag, _) in enumerate(ALLOWED_CACHE_LINES)
                      if p == path and frag in line]
                used.update(("cache", i) for i in ok)
            else:
                ok = [i for i, (p, n, frag, _) in enumerate(ALLOWED_LINES)
                      if p == path and n == name and frag in line]
                used.update(ok)
            if not ok:
                unexpected.append(f"{path}: {name}: {line.strip()}")
    assert not unexpected, ("the harness names a method outside the allowed places (declare "
                            "it on the Method class instead; harness/declared.py):\n"
                            + "\n".join(unexpected))
    stale = [ALLOWED_LINES[i] for i in range(len(ALLOWED_LINES)) if i not in used]
    stale += [ALLOWED_CACHE_LINES[i] for i in range(len(ALLOWED_CACHE_LINES))
              if ("cache", i) not in used]
    assert not stale, f"allowed places that no longer name a method: {stale}"
