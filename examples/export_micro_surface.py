"""Export the level-N micro-surface of a displaced mesh to PLY, for another renderer.

    python examples/export_micro_surface.py [MESH] [--N 16] [--out micro.ply]

Each micro-triangle carries the base face it came from (PLY face property ``base_face``).
"""

import argparse

import trimesh

import dispbench as db

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("mesh", nargs="?", help="a mesh file (default: a demo icosphere)")
p.add_argument("--N", type=int, default=16, help="micro-triangles per base edge")
p.add_argument("--out", default="micro.ply", help="PLY (or OBJ, STL, GLB) to write")
args = p.parse_args()

if args.mesh is None:
    trimesh.creation.icosphere(1).export("ball.ply")
    args.mesh = "ball.ply"
scene = db.scene("mesh", path=args.mesh, displacement={"type": "smooth"})
micro = db.tessellate(scene, args.N)
micro.export(args.out)
print(f"{scene.num_faces} base faces at N = {args.N}: {len(micro.faces)} micro-triangles, "
      f"{len(micro.vertices)} vertices, closed: {micro.is_watertight} -> {args.out}")
