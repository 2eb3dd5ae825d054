"""``dispbench figures``: regenerate the paper's figures and the comparison plots."""

from __future__ import annotations

import argparse
from pathlib import Path

from .cli_common import add_plugin_option


def _cmd_figures(args: argparse.Namespace) -> int:
    from .figures import FIGURES, FigureContext, run_figures

    if args.list:
        for name in FIGURES:
            print(name)
        return 0
    runs = Path(args.results) / "runs.csv"
    # The plots read the benchmark's rows; only a selection of paper figures (diagrams and
    # renders, --only fig...) can be made without them.
    needs_runs = not args.only or any(n.startswith("plot_") for n in args.only)
    if needs_runs and not runs.is_file():
        # Before anything is rendered or written: the plots need the benchmark's rows.
        raise ValueError(f"figures: no {runs}; run `make bench` (or `dispbench bench "
                         "--results FOLDER`) first, or pass --results FOLDER")
    ctx = FigureContext(
        results_dir=Path(args.results), out_dir=Path(args.out or Path(args.results) / "figures"),
        width=args.width, height=args.height, spp=args.spp, seed=args.seed,
        threads=args.threads, progress=not args.quiet, cache=not args.no_cache)
    results = run_figures(ctx, args.only)
    for r in results:
        line = f"{r.name:<24} {r.status:<8} {r.seconds:8.2f} s"
        print(line + (f"  {r.message}" if r.message else ""))
    for note in ctx.notes:
        print(f"note: {note}")
    print(f"timings: {ctx.out_dir / 'timings.csv'}")
    failed = [r.name for r in results if r.status != "ok"]
    if failed:
        print(f"dispbench: {len(failed)} figure(s) not made: {', '.join(failed)}")
        return 1
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``dispbench figures``."""
    s = sub.add_parser("figures", help="regenerate the figures into results/figures/")
    s.add_argument("--only", nargs="+", metavar="NAME", help="only these figures (see --list)")
    s.add_argument("--list", action="store_true", help="list the figure names and exit")
    s.add_argument("--results", default="results", help="folder holding runs.csv")
    s.add_argument("--out", help="output folder (default RESULTS/figures)")
    s.add_argument("--width", type=int, default=320, help="render width in pixels")
    s.add_argument("--height", type=int, default=320, help="render height in pixels")
    s.add_argument("--spp", type=int, default=4, help="render sample passes per pixel")
    s.add_argument("--seed", type=int, default=0, help="render seed")
    s.add_argument("--threads", type=int, default=0, help="threads (0: all cores)")
    s.add_argument("--quiet", action="store_true", help="no progress bars")
    s.add_argument("--no-cache", action="store_true", help="re-render even if cached")
    add_plugin_option(s)
    s.set_defaults(fn=_cmd_figures)
