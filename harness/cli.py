"""The ``dispbench`` command line (``dispbench --help``; ``--help`` on each subcommand)."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence

import numpy as np


def _cmd_list(args: argparse.Namespace) -> int:
    from ..datasets import SCENES
    from ..methods import registry

    print("methods:")
    for name in registry.names():
        cls = registry.get(name)
        print(f"  {name:<10} knob={cls.knob:<5} {cls.description}")
        for p, doc in cls.params.items():
            print(f"      {p:<10} {doc}")
    print("scenes:")
    for name, fn in sorted(SCENES.items()):
        doc = (fn.__doc__ or "").strip().splitlines()[0] if fn.__doc__ else ""
        print(f"  {name:<16} {doc}")
    from ..datasets.raysets import RAYSETS

    print("ray sets:")
    for name, rs in RAYSETS.items():
        print(f"  {name:<16} {rs.description}")
    return 0


def _parse_params(items: Sequence[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for it in items:
        key, sep, val = it.partition("=")
        if not sep:
            raise ValueError(f"--param {it!r}: expected KEY=VALUE")
        try:
            out[key] = json.loads(val)
        except json.JSONDecodeError:
            out[key] = val
    return out


def _cmd_trace(args: argparse.Namespace) -> int:
    from ..datasets import Camera
    from .api import method, scene

    sc = scene(args.scene, **_parse_params(args.scene_param))
    m = method(args.method, N=args.N, threads=args.threads)
    m.prepare(sc)
    rays = Camera(**sc.meta["camera"]).rays(args.width, args.height)
    hits = m.trace(rays)
    summary = {
        "scene": sc.name, "method": args.method, "N": args.N, "rays": len(rays),
        "hit_fraction": float(hits.hit.mean()), "memory_bytes": m.memory_bytes(),
        **{f"mean_{k}": float(v.mean()) for k, v in hits.counters.items()}, **hits.stats,
    }
    print(json.dumps(summary, indent=2))
    if args.out:
        np.savez_compressed(args.out, t=hits.t, prim=hits.prim, bary=hits.bary,
                            normal=hits.normal)
    return 0


# Harness modules that add subcommands: each defines ``add_parser(subparsers)`` that registers
# its subcommand with ``set_defaults(fn=handler)``. One line per module.
SUBCOMMAND_MODULES: tuple[str, ...] = (
    ".bench_cli",
    ".render_cli",
    ".figures_cli",
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``dispbench`` command."""
    p = argparse.ArgumentParser(prog="dispbench", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("list", help="list methods and scenes")
    s.set_defaults(fn=_cmd_list)

    s = sub.add_parser("trace", help="trace a scene's primary rays with one method")
    s.add_argument("--scene", default="icosphere")
    s.add_argument("--scene-param", action="append", default=[], metavar="KEY=VALUE")
    s.add_argument("--method", default="direct")
    s.add_argument("--N", type=int, default=16)
    s.add_argument("--threads", type=int, default=0)
    s.add_argument("--width", type=int, default=256)
    s.add_argument("--height", type=int, default=256)
    s.add_argument("--out", help="write the hits to this .npz")
    s.set_defaults(fn=_cmd_trace)

    for mod in SUBCOMMAND_MODULES:
        importlib.import_module(mod, __package__).add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; bad input exits with status 2 and a one-line reason."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.fn(args))
    except (ValueError, RuntimeError, MemoryError) as e:
        print(f"dispbench: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
