// {"type": "sphere", "radius": R, "center": [x, y, z]}: the h along the interpolated normal
// that lands P + h n on the sphere, the paper's "icosahedron pushed to a sphere". With unit
// radial vertex normals on a sphere of radius r, n is parallel to P - c and h = r (R/|P-c| - 1).
#pragma once
#include <cmath>

#include "program.hpp"
#include "sampled_bound.hpp"

namespace dispbench::disp {

inline double sphere_eval(const DispProgram& prog, int node, const EvalPoint& e) {
    const double* q = prog.par(node);
    double R = q[0];
    V3 d = e.P - V3(q[1], q[2], q[3]);
    // |d + h n|^2 = R^2: the root on the side n points to (outward for a point inside).
    double nn = dot(e.n, e.n), nd = dot(e.n, d), dd = dot(d, d);
    double disc = nd * nd - nn * (dd - R * R);
    if (disc < 0) disc = 0;  // the normal line misses the sphere: take the closest approach
    double s = std::sqrt(disc);
    // The cancellation-free form of (-nd + s) / nn.
    return nd <= 0 ? (s - nd) / nn : (R * R - dd) / (nd + s);
}

inline Interval sphere_bound(const DispProgram& prog, int node, const TriCtx& tri) {
    return sampled_bound(tri, [&](const EvalPoint& e) { return sphere_eval(prog, node, e); });
}

}  // namespace dispbench::disp
