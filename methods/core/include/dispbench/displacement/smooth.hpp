// {"type": "smooth"}: the paper's smoothing displacement (docs/algorithm.md, section 6), built
// from one triangle's vertices p_i and vertex normals n_i only.
//
// Edges: on edge (lo, hi), with weights (w_lo, w_hi) and t = w_hi, the cubic Hermite
//   h(t) = g0 t (1-t)^2 - g1 t^2 (1-t),  g0 = (p_lo - p_hi).n_lo / |n_lo|^2,
//                                          g1 = (p_lo - p_hi).n_hi / |n_hi|^2
// is zero at the vertices and its displaced curve is perpendicular to n there (for unit normals
// this is the paper's g' = (p0 - p1).n). It is symmetric in the two ends, and we evaluate it with
// the ends in mesh-index order, so both faces of an edge get bitwise-identical values.
// Lofts: L_i runs along the lines of constant barycentric b_i, from edge (i, j) to edge (i, k),
// as a cubic Hermite in the line parameter s that takes the edge values at both ends. Its end
// slopes make the displaced surface's tangent along the line perpendicular to m, the normal of
// the edge's displaced curve closest to the interpolated normal (m = n_E minus its component
// along the curve tangent T_e). m depends on the edge alone, so both faces' tangent planes on an
// edge are the plane normal to m: the surface is tangent-plane continuous (our choice of the
// cross slope; the paper leaves it open).
// Blend: h = sum f(b_i) L_i / sum f(b_i), f(t) = 3t^2 - 2t^3. f(0) = f'(0) = 0, so on edge
// (j, k) the blend is the convex mix of L_j and L_k, both equal to the edge curve there with
// gradients satisfying the same (affine) tangency condition.
//
// Parameters: offsets of three tables appended to the program by the Scene (datasets/
// displacement.py link_mesh): vertex positions (V*3), vertex normals (V*3), faces (F*3). The
// evaluator needs the triangle's corners, which EvalPoint does not carry.
// Bound: sampled_bound (dense level-24 sampling plus a Lipschitz margin), checked by the tests.
#pragma once
#include <utility>

#include "program.hpp"
#include "sampled_bound.hpp"

namespace dispbench::disp {

struct SmoothTri {
    V3 p[3], n[3];
    int64_t v[3];
};

inline SmoothTri smooth_tri(const DispProgram& prog, int node, int64_t face) {
    const double* q = prog.par(node);
    const double* pos = prog.params + int64_t(q[0]);
    const double* nrm = prog.params + int64_t(q[1]);
    const double* fac = prog.params + int64_t(q[2]);
    SmoothTri t;
    for (int c = 0; c < 3; ++c) {
        t.v[c] = int64_t(fac[3 * face + c]);
        t.p[c] = load3(pos + 3 * t.v[c]);
        t.n[c] = load3(nrm + 3 * t.v[c]);
    }
    return t;
}

// The edge curve at weights (wa, wb) of corners a, b: its height h, and the normal m of the
// displaced curve there (not unit) with the interpolated normal nE.
struct EdgeSample {
    double h;
    V3 P, nE, m;
};

inline EdgeSample smooth_edge(const SmoothTri& t, int a, int b, double wa, double wb) {
    // Canonical orientation: lower mesh index first.
    if (t.v[a] > t.v[b]) std::swap(a, b), std::swap(wa, wb);
    const V3 &pl = t.p[a], &ph = t.p[b], &nl = t.n[a], &nh = t.n[b];
    V3 d = pl - ph;
    double g0 = dot(d, nl) / dot(nl, nl), g1 = dot(d, nh) / dot(nh, nh);
    EdgeSample s;
    s.h = g0 * wb * wa * wa - g1 * wb * wb * wa;
    double dh = g0 * wa * (wa - 2.0 * wb) - g1 * wb * (2.0 * wa - wb);
    s.P = wa * pl + wb * ph;
    s.nE = wa * nl + wb * nh;
    V3 T = (ph - pl) + dh * s.nE + s.h * (nh - nl);
    s.m = s.nE - (dot(s.nE, T) / dot(T, T)) * T;
    return s;
}

// The slope dh/ds that makes the displaced tangent dP/ds + h' n + h dn/ds perpendicular to m.
inline double smooth_slope(const EdgeSample& e, const V3& dP, const V3& dn) {
    return -dot(dP + e.h * dn, e.m) / dot(e.nE, e.m);
}

// Loft L_i at barycentrics b (face order).
inline double smooth_loft(const SmoothTri& t, const double* b, int i) {
    int j = (i + 1) % 3, k = (i + 2) % 3;
    double rem = b[j] + b[k];
    if (rem == 0.0) return 0.0;  // at vertex i, where h = 0
    double s = b[k] / rem;
    EdgeSample A = smooth_edge(t, i, j, b[i], rem);
    EdgeSample B = smooth_edge(t, i, k, b[i], rem);
    V3 dP = rem * (t.p[k] - t.p[j]), dn = rem * (t.n[k] - t.n[j]);
    double sA = smooth_slope(A, dP, dn), sB = smooth_slope(B, dP, dn);
    // Hermite basis; exact 0 / 1 at s = 0 and s = 1, so the ends reproduce the edge values.
    double u = 1.0 - s;
    double h00 = u * u * (1.0 + 2.0 * s), h01 = s * s * (3.0 - 2.0 * s);
    double h10 = s * u * u, h11 = -s * s * u;
    return A.h * h00 + B.h * h01 + sA * h10 + sB * h11;
}

inline double smooth_weight(double x) { return x * x * (3.0 - 2.0 * x); }

inline double smooth_at(const SmoothTri& t, const double* b) {
    double num = 0.0, den = 0.0;
    for (int i = 0; i < 3; ++i) {
        double w = smooth_weight(b[i]);
        if (w != 0.0) num += w * smooth_loft(t, b, i);
        den += w;
    }
    return num / den;
}

inline double smooth_eval(const DispProgram& prog, int node, const EvalPoint& e) {
    return smooth_at(smooth_tri(prog, node, e.face), e.bary);
}

inline Interval smooth_bound(const DispProgram& prog, int node, const TriCtx& tri) {
    SmoothTri t = smooth_tri(prog, node, tri.face);
    return sampled_bound(tri, [&](const EvalPoint& e) { return smooth_at(t, e.bary); });
}

}  // namespace dispbench::disp
