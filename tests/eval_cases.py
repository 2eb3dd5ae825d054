"""A fixed set of displacement evaluations, for the bitwise test of the evaluators.

``tests/data/eval_golden.npz`` holds the heights of these cases as computed by main's build at
commit fcf3476 (before the evaluator speed-ups); ``make_golden`` regenerates the file. The
sphere cases keep only points whose normal line meets the sphere (disc > 0), because the
other branch was redefined on purpose (closest approach, issue 9 item 4).
"""

from __future__ import annotations

import numpy as np

from dispbench.datasets import Scene, grid_barycentrics

from meshes import square_grid, twisted_sphere_arrays


def _plane(cells: int = 6):
    v, f, n = square_grid(cells)
    v[:, 2] = 0.1 * np.sin(3 * v[:, 0])
    return v, f, n, 2.3 * v[:, :2] - 0.4


def cases() -> dict[str, Scene]:
    """Named scenes covering every displacement type and both noise modes."""
    v, f, n = twisted_sphere_arrays(1, seed=3, lengths=(0.8, 1.2))
    pv, pf, pn, puv = _plane()
    img = np.random.default_rng(9).uniform(-1, 1, (7, 11))
    out = {
        "sphere": Scene(v, f, n, displacement={"type": "sphere", "radius": 1.1,
                                               "center": [0.05, -0.1, 0.02]}),
        "noise": Scene(v, f, n, displacement={"type": "noise", "amplitude": 0.2,
                                              "frequency": 3.0, "octaves": 5, "seed": 4}),
        "turbulence": Scene(v, f, n, displacement={
            "type": "noise", "amplitude": 0.3, "frequency": 1.7, "octaves": 4, "seed": 8,
            "turbulence": True, "gain": 0.6, "lacunarity": 2.2}),
        "smooth": Scene(v, f, n, displacement={"type": "smooth"}),
        "sum": Scene(v, f, n, displacement={"type": "sum", "terms": [
            {"type": "smooth"}, {"type": "constant", "value": 0.01},
            {"type": "scale", "factor": -0.5, "of": {"type": "noise", "amplitude": 0.1,
                                                      "frequency": 5.0, "octaves": 3}}]}),
        "texture": Scene(pv, pf, pn, uv=puv, displacement={
            "type": "texture", "image": img, "amplitude": 0.1, "offset": 0.02,
            "scale": [1.0, 1.4], "wrap": "repeat"}),
        "texture-clamp": Scene(pv, pf, pn, uv=puv, displacement={
            "type": "texture", "image": img, "amplitude": -0.1, "wrap": "clamp"}),
    }
    return out


def points(sc: Scene, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(face ids, barycentrics): the level-5 grid of every face plus random interior points."""
    rng = np.random.default_rng(seed)
    g = grid_barycentrics(5)
    F = sc.num_faces
    fid = np.concatenate([np.repeat(np.arange(F), len(g)), rng.integers(0, F, 500)])
    b = np.concatenate([np.tile(g, (F, 1)), rng.dirichlet([1, 1, 1], 500)])
    return fid.astype(np.int32), b


def sphere_hits(sc: Scene, fid: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mask of the points whose normal line meets the scene's sphere with disc > 0."""
    s = sc.displacement
    P = np.einsum("ij,ijk->ik", b, sc.vertices[sc.faces[fid]])
    n = np.einsum("ij,ijk->ik", b, sc.normals[sc.faces[fid]])
    d = P - np.asarray(s["center"])
    nn, nd, dd = (n * n).sum(1), (n * d).sum(1), (d * d).sum(1)
    return nd * nd - nn * (dd - s["radius"] ** 2) > 1e-9


def make_golden(path: str) -> None:
    """Write the heights of every case to ``path`` (run on the reference build)."""
    arrays = {}
    for name, sc in cases().items():
        fid, b = points(sc)
        h = sc.heights(fid, b)
        if name == "sphere":
            h = np.where(sphere_hits(sc, fid, b), h, np.nan)
        arrays[name] = h
    np.savez_compressed(path, **arrays)


if __name__ == "__main__":
    make_golden("tests/data/eval_golden.npz")
