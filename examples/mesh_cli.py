"""The command line the mesh examples share: a mesh file (or a demo icosphere written here when
none is given), a detail level --N and one output option. Imported by the scripts beside it
(Python puts a script's own folder first on the import path)."""

import argparse

import trimesh


def mesh_arguments(doc: str, N: int, N_help: str, out: tuple[str, str, str],
                   demo_subdivisions: int) -> argparse.Namespace:
    """Parse ``MESH --N --<out>``; without MESH, write ``ball.ply`` (an icosphere of
    ``demo_subdivisions``) and use it. ``out`` is (flag, default, help)."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("mesh", nargs="?", help="a mesh file (default: a demo icosphere)")
    p.add_argument("--N", type=int, default=N, help=N_help)
    p.add_argument(out[0], default=out[1], help=out[2])
    args = p.parse_args()
    if args.mesh is None:
        trimesh.creation.icosphere(demo_subdivisions).export("ball.ply")
        args.mesh = "ball.ply"
    return args
