"""``dispbench render``: one seeded, cached image of a scene through one method."""

from __future__ import annotations

import argparse
import json

from ..methods.level import NAMED
from .cli_common import (
    add_camera_options,
    add_plugin_option,
    add_scene_options,
    camera_from_args,
    image_size,
    parse_params,
    scene_from_args,
)
from .render import MODES


def _level(v: str) -> int | str:
    if v in ("adaptive", *NAMED):
        return v
    try:
        return int(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--N: an integer or 'adaptive' (also 'per-face', "
                                         f"'screen'), got {v!r}") from None


def _cmd_render(args: argparse.Namespace) -> int:
    from .api import render

    sc = scene_from_args(args)
    cam = camera_from_args(args, sc)
    width, height = args.size
    _, info = render(sc, args.method, width, height, camera=cam, spp=args.spp, seed=args.seed,
                     mode=args.mode, ao_rays=args.ao_rays, threads=args.threads,
                     out=args.out, cache=not args.no_cache, return_info=True, N=args.N,
                     **parse_params(args.param))
    print(json.dumps({
        "out": args.out, "scene": sc.name, "method": args.method, "N": info.params.get("N"),
        "size": f"{width}x{height}", "spp": args.spp, "seed": args.seed,
        "cached": info.cached, "seconds": round(info.seconds, 3),
        "trace_s": round(info.trace_s, 3), "rays_traced": info.rays_traced,
        "memory_bytes": info.memory_bytes, "micro_triangles": info.micro_triangles,
        "camera": info.params.get("camera"),
    }, indent=2))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``dispbench render``."""
    s = sub.add_parser("render", help="render a scene through one method (seeded, cached)")
    add_scene_options(s)
    add_camera_options(s)
    s.add_argument("--method", default="direct", help="method name (see dispbench list)")
    add_plugin_option(s)
    s.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="extra method parameter (e.g. step=0.01 for a method without N)")
    s.add_argument("--N", type=_level, default=16,
                   help="detail level, or 'adaptive' (= 'per-face') for the scene's "
                        "meta['N_per_face'], or 'screen' for per-face levels from the camera")
    s.add_argument("--out", default="render.png", help="PNG to write")
    s.add_argument("--size", type=image_size, default="320x320", metavar="WxH",
                   help="image width x height in pixels")
    s.add_argument("--spp", type=int, default=4, help="sample passes per pixel")
    s.add_argument("--ao-rays", type=int, default=2, help="occlusion rays per sample")
    s.add_argument("--seed", type=int, default=0, help="seed of all random samples")
    s.add_argument("--mode", choices=MODES, default="ao",
                   help="ao: light, shadows and ambient occlusion; shade: no occlusion; "
                        "normals: the hit normals as colours")
    s.add_argument("--threads", type=int, default=0, help="threads (0: all cores)")
    s.add_argument("--no-cache", action="store_true", help="render even if cached")
    s.set_defaults(fn=_cmd_render)
