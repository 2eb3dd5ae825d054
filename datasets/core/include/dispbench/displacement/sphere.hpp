// {"type": "sphere", "radius": R, "center": [x, y, z]}: the h along the interpolated normal
// that lands P + h n on the sphere, the paper's "icosahedron pushed to a sphere". With unit
// radial vertex normals on a sphere of radius r, n is parallel to P - c and h = r (R/|P-c| - 1).
//
// Definition (one formula for every point): with d = P - c,
//   h = (-n.d + sqrt(max(0, (n.d)^2 - |n|^2 (|d|^2 - R^2)))) / |n|^2,
// the far root of |d + h n|^2 = R^2 where the normal line meets the sphere, and the closest
// approach -n.d / |n|^2 of the line to the centre where it misses (discriminant < 0). The two
// agree where the discriminant is 0, so h is continuous everywhere.
#pragma once
#include <cmath>

#include "interval.hpp"
#include "program.hpp"

namespace dispbench::disp {

inline double sphere_eval(const DispProgram& prog, int node, const EvalPoint& e) {
    const double* q = prog.par(node);
    double R = q[0];
    V3 d = e.P - V3(q[1], q[2], q[3]);
    double nn = dot(e.n, e.n), nd = dot(e.n, d), dd = dot(d, d);
    double disc = nd * nd - nn * (dd - R * R);
    if (disc <= 0) return -nd / nn;  // the line misses (or touches): closest approach
    double s = std::sqrt(disc);
    // The cancellation-free form of (-nd + s) / nn on each side.
    return nd <= 0 ? (s - nd) / nn : (R * R - dd) / (nd + s);
}

// Enclosure over a sub-triangle: the definition above in D2 interval arithmetic (P, n affine in
// the barycentrics), met with its mean-value form.
inline Iv sphere_box(const DispProgram& prog, int node, const TriCtx& tri, const SubTri& s) {
    const double* q = prog.par(node);
    const double R = q[0];
    const V3 c(q[1], q[2], q[3]);
    const V3 pc[3] = {tri.p[0] - c, tri.p[1] - c, tri.p[2] - c};
    DV3 d = subtri_affine3(s, pc), n = subtri_affine3(s, tri.n);
    D2 nn = norm2(n), nd = dot(n, d), dd = norm2(d);
    D2 disc = sqr(nd) - nn * (dd + (-R * R));
    D2 h = (d2_sqrt(pos_part(disc)) - nd) / nn;
    double cb[3];
    subtri_centroid(s, cb);
    return enclose(h, sphere_eval(prog, node, make_point(tri, cb[0], cb[1], cb[2])));
}

}  // namespace dispbench::disp
