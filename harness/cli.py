"""The dispbench command line: ray tracing displacement-mapped triangle meshes.

Run "dispbench list" for the methods, scenes (with their parameters) and ray sets, and
"dispbench SUBCOMMAND --help" for each subcommand's options. Your own mesh:
"dispbench render --mesh model.obj --height heights.png --amplitude 0.02".
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import sys
import time
import traceback
from collections.abc import Sequence

import numpy as np

from .cli_common import (
    add_plugin_option,
    add_scene_options,
    image_size,
    load_plugins,
    scene_from_args,
)


def _cmd_list(args: argparse.Namespace) -> int:
    from ..datasets import SCENES
    from ..methods import registry

    print("methods:")
    for name in registry.names():
        cls = registry.get(name)
        print(f"  {name:<10} knob={cls.knob:<5} {cls.description}")
        for p, doc in cls.params.items():
            print(f"      {p:<10} {doc}")
    print("scenes (parameters with their defaults; set them with --scene-param KEY=VALUE):")
    for name, fn in sorted(SCENES.items()):
        doc = (fn.__doc__ or "").strip().splitlines()[0] if fn.__doc__ else ""
        print(f"  {name:<16} {doc.replace('``', '')}")
        _print_params(fn)
    from ..datasets.raysets import RAYSETS

    print("ray sets (parameters with their defaults and ranges):")
    for name, rs in RAYSETS.items():
        print(f"  {name:<16} {rs.description}")
        _print_params(rs.make)
    return 0


def _print_params(fn: object) -> None:
    """The keyword parameters of a scene or ray-set generator with their defaults, then what
    each accepts (``checked_params``)."""
    spec = getattr(fn, "param_spec", {})
    params = [p for p in inspect.signature(fn).parameters.values()  # type: ignore[arg-type]
              if p.default is not inspect.Parameter.empty]  # not the scene, points, normals
    if params:
        print("      " + ", ".join(f"{p.name}={p.default!r}" for p in params))
        ranges = [f"{p.name}: {spec[p.name].describe()}" for p in params if p.name in spec]
        if ranges:
            print("        accepts " + "; ".join(ranges))


def _cmd_trace(args: argparse.Namespace) -> int:
    from ..datasets import Camera
    from ..datasets.atomic import write_npz_atomic
    from .api import method

    sc = scene_from_args(args)
    if "camera" not in sc.meta:
        raise ValueError(f"trace: scene {sc.name!r} has no meta['camera'] for primary rays")
    m = method(args.method, N=args.N, threads=args.threads)
    t0 = time.perf_counter()
    stats = m.prepare(sc)
    build_s = time.perf_counter() - t0
    rays = Camera(**sc.meta["camera"]).rays(*args.size)
    t0 = time.perf_counter()
    hits = m.trace(rays)
    trace_s = time.perf_counter() - t0
    summary = {
        "scene": sc.name, "method": args.method, "N": args.N, "threads": args.threads,
        "rays": len(rays), "build_s": round(build_s, 6), "trace_s": round(trace_s, 6),
        "mrays_per_s": round(len(rays) / trace_s / 1e6, 3) if trace_s > 0 else None,
        "hit_fraction": float(hits.hit.mean()), "memory_bytes": m.memory_bytes(),
        "micro_triangles": int(getattr(stats, "micro_triangles", 0) or 0),
        **{f"mean_{k}": float(np.mean(v)) for k, v in hits.counters.items()}, **hits.stats,
    }
    print(json.dumps(summary, indent=2, default=str))
    if args.out:
        # Atomic: a full disk or a killed run leaves no (empty or half) archive behind.
        write_npz_atomic(args.out, t=hits.t, prim=hits.prim, bary=hits.bary,
                         normal=hits.normal,
                         **{f"counter_{k}": np.asarray(v) for k, v in hits.counters.items()})
    return 0


# Harness modules that add subcommands: each defines ``add_parser(subparsers)`` that registers
# its subcommand with ``set_defaults(fn=handler)``. One line per module.
SUBCOMMAND_MODULES: tuple[str, ...] = (
    ".bench_cli",
    ".render_cli",
    ".figures_cli",
    ".leaks",
    ".compare",
)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default, except where there is none to show."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        h = action.help or ""
        d = action.default
        if "default" in h or d is None or d is False or d == [] or d == argparse.SUPPRESS:
            return h
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``dispbench`` command."""
    p = argparse.ArgumentParser(prog="dispbench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--debug", action="store_true",
                   help="on an error, show the Python traceback instead of one line")
    sub = p.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("list", help="list methods, scenes (with parameters) and ray sets")
    add_plugin_option(s)
    s.set_defaults(fn=_cmd_list)

    s = sub.add_parser("trace", help="trace a scene's primary rays with one method")
    add_scene_options(s)
    s.add_argument("--method", default="direct", help="method name (see dispbench list)")
    add_plugin_option(s)
    s.add_argument("--N", type=int, default=16, help="detail level")
    s.add_argument("--threads", type=int, default=0, help="threads (0: all cores)")
    s.add_argument("--size", type=image_size, default="256x256", metavar="WxH",
                   help="primary rays: one per pixel of a W x H image from the scene camera")
    s.add_argument("--out", metavar="FILE.npz",
                   help="write the hits (t, prim, bary, normal) and the counters "
                        "(counter_NAME) to this .npz")
    s.set_defaults(fn=_cmd_trace)

    for mod in SUBCOMMAND_MODULES:
        importlib.import_module(mod, __package__).add_parser(sub)
    for sp in sub.choices.values():
        sp.formatter_class = HelpFormatter
        # Also after the subcommand (dispbench trace ... --debug); SUPPRESS keeps the
        # top-level value when it is not given here.
        sp.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="on an error, show the Python traceback instead of one line")
    return p


def _os_error(e: OSError) -> str:
    """One line naming the path and the cause: ``cannot write 'x/runs.csv': No space left
    on device``."""
    cause = e.strerror or str(e)
    paths = [p for p in (e.filename, e.filename2) if p is not None]
    where = " -> ".join(repr(str(p)) for p in paths)
    return f"{where}: {cause}" if where else cause


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point. Bad input exits with status 2 and a one-line reason naming the field; a
    file-system error (a read-only or full results folder, a missing file) with status 1
    and one line naming the path and the cause. ``--debug`` shows the traceback instead."""
    args = build_parser().parse_args(argv)
    try:
        load_plugins(getattr(args, "plugin", None))
        return int(args.fn(args))
    except (ValueError, RuntimeError, MemoryError) as e:
        if args.debug:
            traceback.print_exc()
        print(f"dispbench: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        if args.debug:
            traceback.print_exc()
        print(f"dispbench: error: {_os_error(e)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
