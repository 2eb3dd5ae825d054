"""``dispbench render``: one seeded, cached image of a scene through one method."""

from __future__ import annotations

import argparse
import json

from .render import MODES, render_with_info


def _level(v: str) -> int | str:
    if v == "adaptive":
        return v
    try:
        return int(v)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--N: an integer or 'adaptive', got {v!r}") from None


def _cmd_render(args: argparse.Namespace) -> int:
    from .api import scene
    from .cli import _parse_params

    sc = scene(args.scene, **_parse_params(args.scene_param))
    _, info = render_with_info(
        sc, args.method, args.N, args.width, args.height, args.spp, args.seed, args.mode,
        ao_rays=args.ao_rays, threads=args.threads,
        method_params=_parse_params(args.param), cache=not args.no_cache, out=args.out,
    )
    print(json.dumps({
        "out": args.out, "scene": sc.name, "method": args.method, "N": info.params.get("N"),
        "size": f"{args.width}x{args.height}", "spp": args.spp, "seed": args.seed,
        "cached": info.cached, "seconds": round(info.seconds, 3),
        "trace_s": round(info.trace_s, 3), "rays_traced": info.rays_traced,
        "memory_bytes": info.memory_bytes, "micro_triangles": info.micro_triangles,
    }, indent=2))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``dispbench render``."""
    s = sub.add_parser("render", help="render a scene through one method (seeded, cached)")
    s.add_argument("--scene", default="icosphere")
    s.add_argument("--scene-param", action="append", default=[], metavar="KEY=VALUE")
    s.add_argument("--method", default="direct")
    s.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="extra method parameter (e.g. step=0.01 for a method without N)")
    s.add_argument("--N", type=_level, default=16,
                   help="detail level, or 'adaptive' for the scene's meta['N_per_face']")
    s.add_argument("--out", default="render.png", help="PNG to write")
    s.add_argument("--width", type=int, default=320)
    s.add_argument("--height", type=int, default=320)
    s.add_argument("--spp", type=int, default=4, help="sample passes per pixel")
    s.add_argument("--ao-rays", type=int, default=2, help="occlusion rays per sample")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--mode", choices=MODES, default="ao")
    s.add_argument("--threads", type=int, default=0)
    s.add_argument("--no-cache", action="store_true", help="render even if cached")
    s.set_defaults(fn=_cmd_render)
