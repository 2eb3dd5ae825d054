"""Your own mesh and height map -> an image.

    python examples/own_mesh_image.py [MESH [HEIGHTS.png]] [--out image.png]

Without arguments it writes a demo torus (with uv) and a height map first, so it runs as is.
"""

import argparse

import numpy as np
import trimesh
from PIL import Image

import dispbench as db

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("mesh", nargs="?", help="a mesh file with uv (default: a demo torus)")
p.add_argument("heights", nargs="?", help="a greyscale PNG/TIFF/EXR (default: demo ripples)")
p.add_argument("--amplitude", type=float, default=0.05, help="height of white, in mesh units")
p.add_argument("--out", default="own_mesh.png", help="the image to write")
args = p.parse_args()

if args.mesh is None:  # a demo model: a torus with (u, v) = its two angles / 2 pi
    torus = trimesh.creation.torus(1.0, 0.35, major_sections=48, minor_sections=24)
    x, y, z = torus.vertices[torus.faces].reshape(-1, 3).T
    uv = np.stack([np.arctan2(y, x), np.arctan2(z, np.hypot(x, y) - 1.0)], 1) / (2 * np.pi) % 1
    uv = uv.reshape(-1, 3, 2)
    for k in range(2):  # faces across the seam: 1 instead of 0, as a modelling tool splits it
        seam = (np.ptp(uv[..., k], axis=1) > 0.5)[:, None] & (uv[..., k] < 0.5)
        uv[..., k][seam] += 1.0
    corners = trimesh.Trimesh(torus.vertices[torus.faces].reshape(-1, 3),
                              np.arange(3 * len(torus.faces)).reshape(-1, 3), process=False)
    corners.visual = trimesh.visual.TextureVisuals(uv=uv.reshape(-1, 2))
    corners.export("torus.obj")  # vertices split along the seam, as OBJ files have them
    args.mesh = "torus.obj"
if args.heights is None:  # demo ripples, 8-bit grey
    s, t = np.meshgrid(np.linspace(0, 1, 128), np.linspace(0, 1, 64))
    ripples = 0.5 + 0.5 * np.sin(2 * np.pi * (8 * s + 3 * t))
    Image.fromarray((255 * ripples).astype(np.uint8)).save("ripples.png")
    args.heights = "ripples.png"

scene = db.scene("mesh", path=args.mesh,
                 displacement={"type": "texture", "image": args.heights,
                               "amplitude": args.amplitude})
image = db.render(scene, "direct", width=240, height=180, N=8, spp=2, out=args.out)
print(f"{scene.name}: {scene.num_faces} faces, image {image.shape} -> {args.out}")
