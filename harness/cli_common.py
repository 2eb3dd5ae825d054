"""Options and argument parsers shared by the CLI's subcommand modules (``cli.py``,
``render_cli.py``, ``figures_cli.py``, ``leaks.py``, ...): each imports this module and none
imports another subcommand module, so there is no import loop between them."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

# --amplitude's default, relative to the mesh's bounding-box diagonal.
DEFAULT_AMPLITUDE_REL = 0.02


def parse_params(items: Sequence[str], flag: str = "--param") -> dict[str, object]:
    """``KEY=VALUE`` items as a dict; VALUE is JSON (``2``, ``0.5``, ``true``, ``[1, 2]``)
    or else a plain string, which the parameter's own check then refuses or accepts."""
    out: dict[str, object] = {}
    for it in items:
        key, sep, val = it.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{flag} {it!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = json.loads(val)
        except json.JSONDecodeError:
            out[key.strip()] = val
    return out


def scene_from_args(args: argparse.Namespace) -> Any:
    """The scene a ``trace`` or ``render`` command line names: ``--mesh FILE`` (with an
    optional ``--height`` image) or ``--scene NAME`` with ``--scene-param`` overrides."""
    from .api import scene

    params = parse_params(args.scene_param, "--scene-param")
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


def positive_int(flag: str, lo: int = 1) -> Any:
    """An argparse type: an integer >= ``lo`` (the error names ``flag``)."""
    def parse(v: str) -> int:
        try:
            x = int(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag}: expected an integer >= {lo}, got {v!r}") \
                from None
        if x < lo:
            raise argparse.ArgumentTypeError(f"{flag}: expected an integer >= {lo}, got {x}")
        return x
    return parse


def point3(flag: str) -> Any:
    """An argparse type: ``X,Y,Z`` as three finite floats (the error names ``flag``)."""
    def parse(v: str) -> tuple[float, float, float]:
        parts = v.split(",")
        try:
            xyz = tuple(float(p) for p in parts)
        except ValueError:
            xyz = ()
        if len(xyz) != 3 or not all(math.isfinite(c) for c in xyz):
            raise argparse.ArgumentTypeError(f"{flag}: expected X,Y,Z (three finite numbers), "
                                             f"got {v!r}")
        return xyz  # type: ignore[return-value]
    return parse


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


def add_plugin_option(s: argparse.ArgumentParser) -> None:
    """``--plugin MODULE|FILE.py`` (repeatable): imported before the subcommand runs, so its
    methods are known to it (``dispbench.harness.cli.main`` loads them)."""
    s.add_argument("--plugin", action="append",
                   help="module or .py file to import first (registers extra methods; "
                        "repeatable, or a,b)")


def plugin_list(items: Sequence[str] | None) -> list[str]:
    """``--plugin`` values, each split at commas."""
    return [x for it in (items or []) for x in it.split(",") if x]


def load_plugins(items: Sequence[str] | None) -> None:
    """Import the ``--plugin`` modules and files; a missing file or a module that fails to
    import is a ValueError naming it (the CLI prints it as one line)."""
    from pathlib import Path

    from ..methods.registry import load_plugins as _load

    for p in plugin_list(items):
        if p.endswith(".py") and not Path(p).is_file():
            raise ValueError(f"--plugin {p!r}: no such file")
        try:
            _load([p])
        except ModuleNotFoundError as e:
            raise ValueError(f"--plugin {p!r}: no module named {e.name!r}") from None


def add_camera_options(s: argparse.ArgumentParser) -> None:
    """``--eye``, ``--target``, ``--up``, ``--fov``: each replaces that field of the scene's
    camera (``db.Camera``); ``--eye`` without ``--target`` frames the scene's bounding
    sphere (looks at its centre; without ``--fov``, with the field of view that just fits)."""
    s.add_argument("--eye", type=point3("--eye"), metavar="X,Y,Z",
                   help="camera position (default: the scene's camera)")
    s.add_argument("--target", type=point3("--target"), metavar="X,Y,Z",
                   help="point looked at (default: the scene's target; with --eye, the "
                        "centre of the scene's bounding sphere)")
    s.add_argument("--up", type=point3("--up"), metavar="X,Y,Z",
                   help="up direction (default: the scene camera's up)")
    s.add_argument("--fov", type=float, metavar="DEG",
                   help="vertical field of view in degrees, in (0, 180) (default: the "
                        "scene camera's; with --eye and no --target, the one that just fits "
                        "the scene's bounding sphere)")


def _fitting_fov(eye: np.ndarray, centre: np.ndarray, radius: float,
                 size: tuple[int, int]) -> float | None:
    """The vertical field of view (degrees) in which the sphere seen from ``eye`` just fits a
    ``size`` = (width, height) image in both directions; None when the eye is inside it."""
    dist = float(np.linalg.norm(eye - centre))
    if dist <= radius:
        return None
    half = math.asin(radius / dist)  # the sphere's angular radius
    aspect = min(1.0, size[0] / size[1])  # a portrait image: the horizontal view is narrower
    fov = 2 * math.degrees(math.atan(math.tan(half) / aspect))
    return fov if fov < 179.0 else None


def camera_from_args(args: argparse.Namespace, sc: Any) -> Any:
    """The scene's camera with the fields given on the command line replaced (None when no
    camera option was given, so that the scene's own is used)."""
    from ..datasets import Camera
    from ..datasets.raysets import bounding_sphere

    if args.eye is None and args.target is None and args.up is None and args.fov is None:
        return None
    base = dict(sc.meta.get("camera") or {})
    if not base and args.eye is None:
        raise ValueError(f"--eye: scene {sc.name!r} has no camera, so --eye is needed")
    fields = dict(base)
    if args.eye is not None:
        fields["eye"] = args.eye
        if args.target is None:  # auto-framing: the whole bounding sphere in view
            centre, radius = bounding_sphere(sc)
            fields["target"] = tuple(float(x) for x in centre)
            fov = _fitting_fov(np.asarray(args.eye, np.float64), centre, radius,
                               getattr(args, "size", (1, 1)))
            if args.fov is None and fov is not None:
                fields["fov_deg"] = fov
    if args.target is not None:
        fields["target"] = args.target
    if args.up is not None:
        fields["up"] = args.up
    if args.fov is not None:
        fields["fov_deg"] = args.fov
    try:
        return Camera(**fields)
    except TypeError as e:  # a scene camera dict with unknown fields
        raise ValueError(f"camera: {e}") from None
