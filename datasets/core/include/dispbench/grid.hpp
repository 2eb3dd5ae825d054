// The level-N grid of one base triangle: grid point (i, j, k) / N with i + j + k = N.
// Every method that builds micro-triangles gets its points here, so the micro-surface is one.
#pragma once
#include <utility>

#include "displacement.hpp"
#include "mesh.hpp"

namespace dispbench {

struct GridPoint {
    V3 P;            // base point
    V3 n;            // interpolated normal
    V3 S;            // displaced point (P + h n, or snapped to a coarser neighbour's, see below)
    double bary[3];  // barycentrics in the face's corner order
    double h;
};

namespace detail {

// A point on the base edge between mesh vertices va and vb, `steps` of `level` from the lower
// index: both faces sharing the edge compute it from the same numbers in the same order, so
// they get bitwise-identical P, n, uv and h, and the micro-surface has no cracks. The uv is
// that of `uv_face`, the edge's lowest-index face (MeshView::uv_edge_face), or at a base
// vertex that of the vertex's lowest-index face, so a uv seam does not open the surface.
inline void edge_point(const MeshView& m, int32_t va, int32_t vb, int ca, int cb, int level,
                       int64_t uv_face, EvalPoint& e) {
    if (va > vb) std::swap(va, vb), std::swap(ca, cb);
    const double wa = double(ca) / level, wb = double(cb) / level;
    e.P = wa * m.p(va) + wb * m.p(vb);
    e.n = wa * m.n(va) + wb * m.n(vb);
    e.uv[0] = e.uv[1] = 0.0;
    if (m.uv) {
        if (cb == 0) uv_face = m.uv_vertex_face[va];
        if (ca == 0) uv_face = m.uv_vertex_face[vb];
        const double *ua = m.corner_uv(uv_face, va), *ub = m.corner_uv(uv_face, vb);
        e.uv[0] = wa * ua[0] + wb * ub[0];
        e.uv[1] = wa * ua[1] + wb * ub[1];
    }
}

// The face whose uv the points of face f's edge opposite corner `edge` take.
inline int64_t uv_edge_face(const MeshView& m, int64_t f, int edge) {
    return m.uv_edge_face ? m.uv_edge_face[3 * f + edge] : f;
}

}  // namespace detail

// Grid point (i, j, k) of face f at level N. On an edge shared with a face of lower level Ne,
// the displaced point S is snapped to the neighbour's nearest level-Ne point, so that edges
// between different levels conform; P and n stay this face's own (the walk's side tests use
// them).
inline GridPoint grid_point(const MeshView& m, const DispProgram& prog, int64_t f, int N, int i,
                            int j, int k) {
    const int c[3] = {i, j, k};
    const int32_t v[3] = {m.corner(f, 0), m.corner(f, 1), m.corner(f, 2)};
    const double invN = 1.0 / N;
    const int zeros = (i == 0) + (j == 0) + (k == 0);
    EvalPoint e;
    for (int q = 0; q < 3; ++q) e.bary[q] = c[q] * invN;
    e.face = f;
    int edge = -1;  // the corner opposite the edge the point lies on, if only on one edge
    if (zeros == 2) {
        const int a = (i != 0) ? 0 : (j != 0 ? 1 : 2);
        detail::edge_point(m, v[a], v[a], N, 0, N, f, e);
    } else if (zeros == 1) {
        edge = (i == 0) ? 0 : (j == 0 ? 1 : 2);
        const int a = (edge + 1) % 3, b = (edge + 2) % 3;
        detail::edge_point(m, v[a], v[b], c[a], c[b], N, detail::uv_edge_face(m, f, edge), e);
    } else {
        double w[3] = {i * invN, j * invN, k * invN};
        e.P = w[0] * m.p(v[0]) + w[1] * m.p(v[1]) + w[2] * m.p(v[2]);
        e.n = w[0] * m.n(v[0]) + w[1] * m.n(v[1]) + w[2] * m.n(v[2]);
        const double* u = m.uv ? m.uv + 6 * f : nullptr;  // interior: the face's own uv
        e.uv[0] = u ? w[0] * u[0] + w[1] * u[2] + w[2] * u[4] : 0.0;
        e.uv[1] = u ? w[0] * u[1] + w[1] * u[3] + w[2] * u[5] : 0.0;
    }
    GridPoint g;
    g.P = e.P;
    g.n = e.n;
    for (int q = 0; q < 3; ++q) g.bary[q] = e.bary[q];

    const int Ne = (edge >= 0 && m.edge_N) ? m.edge_N[3 * f + edge] : N;
    if (Ne < N) {
        // Snap S to the nearest level-Ne point of the edge, computed exactly as the coarser
        // neighbour computes it: the fine boundary polyline becomes the coarse one (with some
        // repeated points, whose zero-area micro-triangles no ray hits), with no T-junction.
        const int a = (edge + 1) % 3, b = (edge + 2) % 3;
        const bool a_first = v[a] < v[b];
        const int32_t v_lo = a_first ? v[a] : v[b], v_hi = a_first ? v[b] : v[a];
        const int from_lo = a_first ? c[b] : c[a];                // fine steps from v_lo
        const int coarse = int((2 * int64_t(from_lo) * Ne + N) / (2 * int64_t(N)));  // nearest
        EvalPoint ec = e;
        detail::edge_point(m, v_lo, v_hi, Ne - coarse, coarse, Ne,
                           detail::uv_edge_face(m, f, edge), ec);
        // The coarse point's own barycentrics, computed as the coarser face computes its grid
        // points (steps times 1/Ne): evaluators that read barycentrics (smooth) then give the
        // neighbour's height bitwise, and the edge has no crack.
        const double invNe = 1.0 / Ne;
        ec.bary[edge] = 0.0;
        ec.bary[a] = (a_first ? Ne - coarse : coarse) * invNe;
        ec.bary[b] = (a_first ? coarse : Ne - coarse) * invNe;
        g.h = eval_height(prog, ec);
        g.S = ec.P + g.h * ec.n;
        return g;
    }
    g.h = eval_height(prog, e);
    g.S = g.P + g.h * g.n;
    return g;
}

}  // namespace dispbench
