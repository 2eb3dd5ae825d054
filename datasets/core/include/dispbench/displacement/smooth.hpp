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
// Bound: smooth_box, the same formulas in D2 interval arithmetic over a sub-triangle (see
// interval.hpp), refined by the face's branch and bound.
#pragma once
#include <utility>

#include "interval.hpp"
#include "program.hpp"

namespace dispbench::disp {

struct SmoothTri {
    V3 p[3], n[3];
    int64_t v[3];
    double g[3][2];  // (g0, g1) of the edge opposite each corner, ends in mesh-index order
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
    // The edges' Hermite coefficients, once per point rather than once per loft end (the
    // same expressions, so the same doubles).
    for (int e = 0; e < 3; ++e) {
        int a = (e + 1) % 3, b = (e + 2) % 3;
        if (t.v[a] > t.v[b]) std::swap(a, b);
        const V3 d = t.p[a] - t.p[b];
        t.g[e][0] = dot(d, t.n[a]) / dot(t.n[a], t.n[a]);
        t.g[e][1] = dot(d, t.n[b]) / dot(t.n[b], t.n[b]);
    }
    return t;
}

// The edge curve at weights (wa, wb) of corners a, b: its height h, and the normal m of the
// displaced curve there (not unit) with the interpolated normal nE.
struct EdgeSample {
    double h;
    V3 nE, m;
};

inline EdgeSample smooth_edge(const SmoothTri& t, int a, int b, double wa, double wb) {
    // Canonical orientation: lower mesh index first.
    if (t.v[a] > t.v[b]) std::swap(a, b), std::swap(wa, wb);
    const V3 &pl = t.p[a], &ph = t.p[b], &nl = t.n[a], &nh = t.n[b];
    const double g0 = t.g[3 - a - b][0], g1 = t.g[3 - a - b][1];
    EdgeSample s;
    s.h = g0 * wb * wa * wa - g1 * wb * wb * wa;
    double dh = g0 * wa * (wa - 2.0 * wb) - g1 * wb * (2.0 * wa - wb);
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

// -- The enclosure: the formulas above with D2 weights over a sub-triangle -----------------

struct EdgeBox {
    D2 h, h_rem;  // the edge height and h / rem (rem: the weight of the loft's far side)
    DV3 T, nxT;   // the curve tangent and nE x T
    D2 nxT2;      // |nE x T|^2
};

inline DV3 d2_times(const D2& s, const V3& a) { return {s * d2_const(a.x), s * d2_const(a.y), s * d2_const(a.z)}; }

// The edge sample at weights (w_i, rem) of corners (i, e), as smooth_edge computes it. h has
// the factor rem, divided out exactly in h_rem.
inline EdgeBox smooth_edge_box(const SmoothTri& t, int i, int e, const D2& wi, const D2& rem) {
    int a = i, b = e;
    D2 wa = wi, wb = rem;
    bool rem_is_b = true;
    if (t.v[a] > t.v[b]) std::swap(a, b), std::swap(wa, wb), rem_is_b = false;
    const V3 &pl = t.p[a], &ph = t.p[b], &nl = t.n[a], &nh = t.n[b];
    // The same doubles as smooth_edge: the function bounded is the one evaluated.
    const double g0 = t.g[3 - a - b][0], g1 = t.g[3 - a - b][1];
    EdgeBox s;
    // h = g0 wb wa^2 - g1 wb^2 wa = wb (g0 wa^2 - g1 wb wa) = wa (g0 wb wa - g1 wb^2).
    s.h_rem = rem_is_b ? g0 * sqr(wa) - g1 * (wb * wa) : g0 * (wb * wa) - g1 * sqr(wb);
    s.h = rem * s.h_rem;
    D2 dh = g0 * (wa * (wa - 2.0 * wb)) - g1 * (wb * (2.0 * wa - wb));
    DV3 nE = d2_times(wa, nl) + d2_times(wb, nh);
    s.T = dv3_const(ph - pl) + dh * nE + d2_times(s.h, nh - nl);
    s.nxT = cross(nE, s.T);
    s.nxT2 = norm2(s.nxT);
    return s;
}

inline D2 scaled(const D2& a, const Iv& k) { return {a.v, a.du * k, a.dv * k}; }

// Loft L_i = rem * H(s) with H = A.h_rem h00 + B.h_rem h01 + sA' h10 + sB' h11 (the slopes
// sA = rem sA' since dP and dn carry the factor rem). s = b_k / rem has derivatives of order
// 1 / rem, unbounded at vertex i; H is therefore evaluated with every input derivative scaled
// by rem (rem ds = db_k - s drem is bounded), which scales H's derivatives by rem, and then
// dL = drem H + rem dH. The enclosure stays first order at the vertex instead of blowing up.
inline D2 smooth_loft_box(const SmoothTri& t, const D2* b, int i) {
    int j = (i + 1) % 3, k = (i + 2) % 3;
    D2 rem = b[j] + b[k];
    Iv sv = rem.v.lo > 0 ? meet((b[k] / rem).v, {0.0, 1.0}) : Iv{0.0, 1.0};
    D2 s{sv, b[k].du - sv * rem.du, b[k].dv - sv * rem.dv};  // derivatives already x rem
    D2 wi = scaled(b[i], rem.v), r = scaled(rem, rem.v);
    EdgeBox A = smooth_edge_box(t, i, j, wi, r);
    EdgeBox B = smooth_edge_box(t, i, k, wi, r);
    const V3 dP = t.p[k] - t.p[j], dn = t.n[k] - t.n[j];
    // smooth_slope's -V.m / nE.m with m = nE - (nE.T / T.T) T, by Lagrange's identity
    // -(V x T).(nE x T) / |nE x T|^2: no cancelling terms, a denominator >= 0 by construction.
    auto slope = [&](const EdgeBox& E) {
        DV3 V = dv3_const(dP) + d2_times(E.h, dn);
        return -(dot(cross(V, E.T), E.nxT) / E.nxT2);
    };
    D2 sA = slope(A), sB = slope(B);
    D2 u = d2_const(1.0) - s;
    D2 h00 = sqr(u) * (2.0 * s + 1.0), h01 = sqr(s) * (d2_const(3.0) - 2.0 * s);
    D2 h10 = s * sqr(u), h11 = -(sqr(s) * u);
    D2 H = A.h_rem * h00 + B.h_rem * h01 + sA * h10 + sB * h11;  // derivatives x rem
    return {rem.v * H.v, rem.du * H.v + H.du, rem.dv * H.v + H.dv};
}

inline Iv smooth_box(const DispProgram& prog, int node, const TriCtx& tri, const SubTri& st) {
    SmoothTri t = smooth_tri(prog, node, tri.face);
    D2 b[3] = {subtri_bary(st, 0), subtri_bary(st, 1), subtri_bary(st, 2)};
    D2 num = d2_const(0.0), den = d2_const(0.0);
    for (int i = 0; i < 3; ++i) {
        D2 w = sqr(b[i]) * (d2_const(3.0) - 2.0 * b[i]);
        num = num + w * smooth_loft_box(t, b, i);
        den = den + w;
    }
    D2 h = num / den;
    double c[3];
    subtri_centroid(st, c);
    return enclose(h, smooth_at(t, c));
}

}  // namespace dispbench::disp
