"""A method comparison on your own scene -> a tidy table (one row per method and ray).

    python examples/compare_methods.py [MESH] [--N 8] [--csv compare.csv]
"""

import pandas as pd
from mesh_cli import mesh_arguments

import dispbench as db

args = mesh_arguments(__doc__, 8, "detail level of every method",
                      ("--csv", "compare.csv", "where to write the per-ray table"), 2)
scene = db.scene("mesh", path=args.mesh,
                 displacement={"type": "noise", "amplitude": 0.03, "frequency": 3.0})
rays = db.rays("primary", scene, width=64, height=48)

frames = []
for name in ("direct", "pretess", "march"):
    m = db.method(name, N=args.N, threads=2)
    m.prepare(scene)
    frame = m.trace(rays).to_pandas(rays)
    frames.append(frame.assign(method=name, ray=range(len(frame))))
table = pd.concat(frames, ignore_index=True)
table.to_csv(args.csv, index=False)

# One line per method: hit fraction, and t against direct on the rays both hit.
ref = table[table.method == "direct"].set_index("ray")
summary = table.groupby("method").apply(
    lambda g: pd.Series({
        "hit_fraction": g.hit.mean(),
        "agree_with_direct": (g.set_index("ray").hit == ref.hit).mean(),
        "max_dt": (g.set_index("ray").t - ref.t)[g.set_index("ray").hit & ref.hit].abs().max(),
    }), include_groups=False)
print(summary.to_string())
print(f"{len(table)} rows -> {args.csv}")
