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
from collections.abc import Sequence
from typing import Any

import numpy as np

# --amplitude's default, relative to the mesh's bounding-box diagonal.
DEFAULT_AMPLITUDE_REL = 0.02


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
        params = inspect.signature(fn).parameters.values()
        if params:
            print("      " + ", ".join(f"{p.name}={p.default!r}" for p in params))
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


def scene_from_args(args: argparse.Namespace) -> Any:
    """The scene a ``trace`` or ``render`` command line names: ``--mesh FILE`` (with an
    optional ``--height`` image) or ``--scene NAME`` with ``--scene-param`` overrides."""
    from .api import scene

    params = _parse_params(args.scene_param)
    if args.mesh is None:
        if args.height is not None:
            raise ValueError("--height: needs --mesh FILE (a height map displaces a mesh file)")
        return scene(args.scene, **params)
    if args.height is not None:
        amp = args.amplitude
        if amp is None:  # a fraction of the mesh's size, so any unit works out of the box
            from ..datasets.mesh_io import read_trimesh

            amp = DEFAULT_AMPLITUDE_REL * float(np.linalg.norm(np.ptp(
                read_trimesh(args.mesh).vertices, axis=0)))
        params["displacement"] = {"type": "texture", "image": args.height,
                                  "amplitude": float(amp), "wrap": args.wrap}
    elif args.amplitude is not None:
        raise ValueError("--amplitude: needs --height IMAGE")
    return scene("mesh", path=args.mesh, **params)


def image_size(v: str) -> tuple[int, int]:
    """``WxH`` (e.g. ``320x240``) as (width, height), for ``--size``."""
    w, sep, h = v.lower().partition("x")
    try:
        size = (int(w), int(h)) if sep else (int(w), int(w))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size: expected WxH such as 320x240, got {v!r}") \
            from None
    if min(size) < 1:
        raise argparse.ArgumentTypeError(f"--size: both sides must be >= 1, got {v!r}")
    return size


def add_scene_options(s: argparse.ArgumentParser) -> None:
    """The scene options shared by ``trace`` and ``render``."""
    s.add_argument("--scene", default="icosphere",
                   help="built-in scene name (see dispbench list); ignored with --mesh")
    s.add_argument("--scene-param", action="append", default=[], metavar="KEY=VALUE",
                   help="scene parameter (repeatable; VALUE is JSON or a string)")
    s.add_argument("--mesh", metavar="FILE",
                   help="your own mesh file (OBJ, PLY, STL, glTF, ... anything trimesh reads)")
    s.add_argument("--height", metavar="IMAGE",
                   help="height map (PNG 8/16-bit as [0, 1], float TIFF/EXR as stored) over "
                        "the mesh's uv; needs --mesh")
    s.add_argument("--amplitude", type=float,
                   help=f"height of a height-map value of 1, in mesh units (default: "
                        f"{DEFAULT_AMPLITUDE_REL:g} x the mesh's bounding-box diagonal)")
    s.add_argument("--wrap", choices=("repeat", "clamp"), default="repeat",
                   help="height-map addressing outside [0, 1] uv")


def _cmd_trace(args: argparse.Namespace) -> int:
    from ..datasets import Camera
    from .api import method

    sc = scene_from_args(args)
    m = method(args.method, N=args.N, threads=args.threads)
    m.prepare(sc)
    rays = Camera(**sc.meta["camera"]).rays(*args.size)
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
    sub = p.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("list", help="list methods, scenes (with parameters) and ray sets")
    s.set_defaults(fn=_cmd_list)

    s = sub.add_parser("trace", help="trace a scene's primary rays with one method")
    add_scene_options(s)
    s.add_argument("--method", default="direct", help="method name (see dispbench list)")
    s.add_argument("--N", type=int, default=16, help="detail level")
    s.add_argument("--threads", type=int, default=0, help="threads (0: all cores)")
    s.add_argument("--size", type=image_size, default="256x256", metavar="WxH",
                   help="primary rays: one per pixel of a W x H image from the scene camera")
    s.add_argument("--out", help="write the hits (t, prim, bary, normal) to this .npz")
    s.set_defaults(fn=_cmd_trace)

    for mod in SUBCOMMAND_MODULES:
        importlib.import_module(mod, __package__).add_parser(sub)
    for sp in sub.choices.values():
        sp.formatter_class = HelpFormatter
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
