"""``dispbench bench``: run a suite (or a selection of it) and write results and tables."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any


def _split(items: list[str] | None) -> list[str]:
    return [x for it in (items or []) for x in it.split(",") if x]


def empty_selection(suite: Any, sel: Any) -> str:
    """Why a selection matches no run of ``suite``: the first filter whose values match
    nothing, with the values the suite has, or that the filters match only apart."""
    from .labels import describe

    jobs = suite.jobs
    have = {
        "--method": ({j.method.name for j in jobs}, sel.methods),
        "--scene": ({j.scene.name for j in jobs}, sel.scenes),
        "--rayset": ({j.rayset.name for j in jobs}, sel.raysets),
        "--threads": ({str(j.threads) for j in jobs}, [str(t) for t in sel.threads]),
        "--N": ({str(j.knob_value) for j in jobs}, sel.levels),
    }
    for flag, (exists, wanted) in have.items():
        missing = [w for w in wanted if w not in exists]
        if missing:
            return (f"suite {suite.name!r}: {flag} {','.join(missing)} matches no run; the "
                    f"suite has {flag} {describe(exists)}")
    used = ", ".join(f"{flag} {','.join(w)}" for flag, (_, w) in have.items() if w)
    return (f"suite {suite.name!r}: each filter matches some run but no run matches them all "
            f"({used}); `dispbench bench --suite {suite.path} --dry-run` lists the runs")


def cmd_bench(args: argparse.Namespace) -> int:
    """Handler of ``dispbench bench``."""
    from . import results, tables
    from .runner import Options, Selection, run_suite
    from .suite import builtin_suites, default_results_dir, load_suite
    from .worker import import_plugins

    if args.list_suites:
        print("\n".join(builtin_suites()))
        return 0
    # A suite file writes to a folder of its own unless --results says otherwise, never into
    # the committed results/ of the built-in suites.
    results_dir = Path(args.results) if args.results else default_results_dir(args.suite)
    opts = Options(results_dir=results_dir, cache_dir=Path(args.cache),
                   force=args.force, plugins=_split(args.plugin), executor=args.executor,
                   scheduler=args.scheduler, progress=not args.no_progress,
                   time_limit_s=args.time_limit, repeats=args.repeats)
    if args.recompute_metrics:
        from .runner import recompute_metrics

        n, skipped = recompute_metrics(opts.results_dir, opts.cache_dir)
        tables.write_all(opts.results_dir, opts.cache_dir)
        print(f"rescored {n} row(s) from {opts.results_dir / 'raw'}")
        for why, k in sorted(skipped.items()):
            print(f"not rescored: {k} ok row(s), {why} (cache {opts.cache_dir})",
                  file=sys.stderr)
        return 0
    if args.tables_only:
        if not results.read_rows(opts.results_dir / "runs.csv"):
            raise ValueError(f"--tables-only: no runs in {opts.results_dir / 'runs.csv'} "
                             "(missing or empty); run `dispbench bench` first or pass "
                             "--results FOLDER")
        for p in tables.write_all(opts.results_dir, opts.cache_dir):
            print(p)
        return 0
    import_plugins(opts.plugins)  # plugin methods decide their knob names
    suite = load_suite(args.suite)
    try:
        threads = [int(t) for t in _split(args.threads)]
    except ValueError:
        raise ValueError(f"--threads: expected integers, got {args.threads}") from None
    sel = Selection(_split(args.method), _split(args.scene), _split(args.rayset), threads,
                    _split(args.N))
    selected = [j for j in suite.jobs if sel.keep(j)]
    if not selected:
        raise ValueError(empty_selection(suite, sel))
    if args.dry_run:
        for j in selected:
            print(j.run_key, j.label())
        return 0
    t0 = time.perf_counter()
    try:
        written = run_suite(suite, opts, sel)
    except KeyboardInterrupt:
        print("\ndispbench: interrupted; finished rows are in "
              f"{opts.results_dir / 'runs.csv'} and a rerun resumes", file=sys.stderr)
        return 130
    from .runner import current_set

    if suite.tools and len(selected) == len(suite.jobs):
        _run_tools(suite.tools, opts.results_dir)
    keys = {j.run_key for j in selected}
    _, here = current_set()
    # The selected runs as this machine and commit measured them (with Dask: the hosts that
    # ran them); other sets' rows of the same configurations are reported apart in the
    # results README, not here.
    sets = {results.set_key(r) for r in written} | {here}
    rows: list[dict[str, Any]] = [r for r in results.read_rows(opts.results_dir / "runs.csv")
                                  if r["run_key"] in keys and results.set_key(r) in sets]
    print(tables.summary(rows))
    skipped = len(selected) - len(written)
    bad = [r for r in rows if r.get("status") != "ok"]
    print(f"\n{len(written)} run(s) in {time.perf_counter() - t0:.1f} s, {skipped} finished "
          f"before (skipped; --force reruns), {len(bad)} not ok; results in {opts.results_dir}")
    return 0


def _run_tools(tools: list[str], results_dir: Path) -> None:
    """Run a suite's benchmark tools, each in its own process (like a run), each writing
    ``<results>/<tool>.md``; a failing tool is reported, not fatal."""
    import subprocess

    for name in tools:
        out = results_dir / f"{name}.md"
        r = subprocess.run([sys.executable, "-m", f"dispbench.harness.tools.{name}", "--out",
                            str(out)], stdout=subprocess.DEVNULL, check=False)
        print(f"tool {name}: " + (f"wrote {out}" if r.returncode == 0 else
                                  f"failed (exit {r.returncode})"), file=sys.stderr)


# Selection filters (repeatable) and on/off switches of ``dispbench bench``.
_FILTERS = (("--method", "methods (repeat or a,b)"), ("--scene", "scenes (registry names)"),
            ("--rayset", "ray sets"), ("--threads", "thread counts"), ("--N", "knob values"))
_SWITCHES = (
    ("--force", "rerun finished rows too"),
    ("--no-progress", "no progress bar"),
    ("--dry-run", "list the selected runs and exit"),
    ("--tables-only", "regenerate tables and README from runs.csv; run nothing"),
    ("--recompute-metrics", "rescore ok rows from raw outputs and cached references; run "
     "nothing"),
    ("--list-suites", "list built-in suites"),
)


def add_parser(sub: Any) -> None:
    """Register the ``bench`` subcommand."""
    s = sub.add_parser("bench", help="run a benchmark suite: isolated runs, tables, README",
                       description=__doc__)
    s.add_argument("--suite", default="default",
                   help="built-in suite name (quick, default, paper) or a path to a .toml")
    for flag, what in _FILTERS:
        s.add_argument(flag, action="append", help=f"only these {what}")
    s.add_argument("--results", default=None,
                   help="results folder (default: results for a built-in suite, "
                   "dispbench-results/<suite file stem> for a suite file)")
    s.add_argument("--cache", default=".cache",
                   help="cache folder for ray sets and references (default: .cache)")
    s.add_argument("--plugin", action="append",
                   help="module or .py file to import first (registers extra methods)")
    s.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local: one run at a time here (default); dask: an existing cluster")
    s.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://10.0.0.1:8786")
    s.add_argument("--time-limit", type=float, help="override the suite's per-run limit (s)")
    s.add_argument("--repeats", type=int, help="override the suite's timed repeats")
    for flag, what in _SWITCHES:
        s.add_argument(flag, action="store_true", help=what)
    s.set_defaults(fn=cmd_bench)
