"""Export the level-N micro-surface of a displaced mesh to PLY, for another renderer.

    python examples/export_micro_surface.py [MESH] [--N 16] [--out micro.ply]

Each micro-triangle carries the base face it came from (PLY face property ``base_face``).
"""

from mesh_cli import mesh_arguments

import dispbench as db

args = mesh_arguments(__doc__, 16, "micro-triangles per base edge",
                      ("--out", "micro.ply", "PLY (or OBJ, STL, GLB) to write"), 1)
scene = db.scene("mesh", path=args.mesh, displacement={"type": "smooth"})
micro = db.tessellate(scene, args.N)
micro.export(args.out)
print(f"{scene.num_faces} base faces at N = {args.N}: {len(micro.faces)} micro-triangles, "
      f"{len(micro.vertices)} vertices, closed: {micro.is_watertight} -> {args.out}")
