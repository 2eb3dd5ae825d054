// The level-N grid of one base triangle: grid point (i, j, k) / N with i + j + k = N.
// Every method that builds micro-triangles gets its points here, so the micro-surface is one.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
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

// The level-N grid of face f with its per-face constants read once (corner vertices, their
// positions and normals, 1/N, the edges' levels and uv faces), for kernels that evaluate many
// of the face's points (direct's walk): point(i, j, k) is grid_point(m, prog, f, N, i, j, k),
// which is implemented with it, so the two cannot drift apart by a bit.
struct FaceGrid {
    const MeshView& m;
    const DispProgram& prog;
    int64_t f;
    int N;
    double invN;
    int32_t v[3];
    V3 p[3], n[3];
    int Ne[3];             // level of the edge opposite each corner (N: no snapping there)
    int64_t uv_face[3];    // the face whose uv the points of each edge take
    bool coarser_edge;     // some edge is shared with a coarser face (its points snap)

    FaceGrid(const MeshView& mesh, const DispProgram& pr, int64_t face, int level)
        : m(mesh), prog(pr), f(face), N(level), invN(1.0 / level) {
        coarser_edge = false;
        for (int q = 0; q < 3; ++q) {
            v[q] = m.corner(f, q);
            p[q] = m.p(v[q]);
            n[q] = m.n(v[q]);
            Ne[q] = m.edge_N ? m.edge_N[3 * f + q] : N;
            coarser_edge |= Ne[q] < N;
            uv_face[q] = detail::uv_edge_face(m, f, q);
        }
    }

    // The point between corners qa and qb (mesh vertices v[qa], v[qb]), `ca` and `cb` steps
    // of `level` from each: detail::edge_point from the corners' cached positions.
    void edge_point(int qa, int qb, int ca, int cb, int level, int64_t uvf, EvalPoint& e) const {
        if (v[qa] > v[qb]) std::swap(qa, qb), std::swap(ca, cb);
        const double wa = double(ca) / level, wb = double(cb) / level;
        e.P = wa * p[qa] + wb * p[qb];
        e.n = wa * n[qa] + wb * n[qb];
        e.uv[0] = e.uv[1] = 0.0;
        if (m.uv) {
            if (cb == 0) uvf = m.uv_vertex_face[v[qa]];
            if (ca == 0) uvf = m.uv_vertex_face[v[qb]];
            const double *ua = m.corner_uv(uvf, v[qa]), *ub = m.corner_uv(uvf, v[qb]);
            e.uv[0] = wa * ua[0] + wb * ub[0];
            e.uv[1] = wa * ua[1] + wb * ub[1];
        }
    }

    // P, n and uv of an interior point (no coordinate 0); e.bary is already set.
    void interior(int i, int j, int k, EvalPoint& e) const {
        const double w[3] = {i * invN, j * invN, k * invN};
        e.P = w[0] * p[0] + w[1] * p[1] + w[2] * p[2];
        e.n = w[0] * n[0] + w[1] * n[1] + w[2] * n[2];
        const double* u = m.uv ? m.uv + 6 * f : nullptr;  // interior: the face's own uv
        e.uv[0] = u ? w[0] * u[0] + w[1] * u[2] + w[2] * u[4] : 0.0;
        e.uv[1] = u ? w[0] * u[1] + w[1] * u[3] + w[2] * u[5] : 0.0;
    }

    // Only P, n and S of point(i, j, k), from the same expressions: the interior points (all
    // but O(N) of the grid's) take a short path that inlines into a kernel's loop.
    void place(int i, int j, int k, V3& P, V3& nrm, V3& S) const {
        if (i == 0 || j == 0 || k == 0) {
            const GridPoint g = point(i, j, k);
            P = g.P, nrm = g.n, S = g.S;
            return;
        }
        EvalPoint e;
        e.bary[0] = i * invN, e.bary[1] = j * invN, e.bary[2] = k * invN;
        e.face = f;
        interior(i, j, k, e);
        const double h = eval_height(prog, e);
        P = e.P, nrm = e.n, S = e.P + h * e.n;
    }

    // Grid point (i, j, k), i + j + k = N: see grid_point.
    GridPoint point(int i, int j, int k) const {
        const int c[3] = {i, j, k};
        const int zeros = (i == 0) + (j == 0) + (k == 0);
        EvalPoint e;
        for (int q = 0; q < 3; ++q) e.bary[q] = c[q] * invN;
        e.face = f;
        int edge = -1;  // the corner opposite the edge the point lies on, if only on one edge
        if (zeros == 2) {
            const int a = (i != 0) ? 0 : (j != 0 ? 1 : 2);
            edge_point(a, a, N, 0, N, f, e);
        } else if (zeros == 1) {
            edge = (i == 0) ? 0 : (j == 0 ? 1 : 2);
            const int a = (edge + 1) % 3, b = (edge + 2) % 3;
            edge_point(a, b, c[a], c[b], N, uv_face[edge], e);
        } else {
            interior(i, j, k, e);
        }
        GridPoint g;
        g.P = e.P;
        g.n = e.n;
        for (int q = 0; q < 3; ++q) g.bary[q] = e.bary[q];

        const int Nedge = edge >= 0 ? Ne[edge] : N;
        if (Nedge < N) {
            // Snap S to the nearest level-Ne point of the edge, computed exactly as the coarser
            // neighbour computes it: the fine boundary polyline becomes the coarse one (with
            // some repeated points, whose zero-area micro-triangles no ray hits), with no
            // T-junction.
            const int a = (edge + 1) % 3, b = (edge + 2) % 3;
            const bool a_first = v[a] < v[b];
            const int q_lo = a_first ? a : b, q_hi = a_first ? b : a;
            const int from_lo = a_first ? c[b] : c[a];  // fine steps from the lower vertex
            const int coarse = int((2 * int64_t(from_lo) * Nedge + N) / (2 * int64_t(N)));
            EvalPoint ec = e;
            edge_point(q_lo, q_hi, Nedge - coarse, coarse, Nedge, uv_face[edge], ec);
            // The coarse point's own barycentrics, computed as the coarser face computes its
            // grid points (steps times 1/Ne): evaluators that read barycentrics (smooth) then
            // give the neighbour's height bitwise, and the edge has no crack.
            const double invNe = 1.0 / Nedge;
            ec.bary[edge] = 0.0;
            ec.bary[a] = (a_first ? Nedge - coarse : coarse) * invNe;
            ec.bary[b] = (a_first ? coarse : Nedge - coarse) * invNe;
            g.h = eval_height(prog, ec);
            g.S = ec.P + g.h * ec.n;
            return g;
        }
        g.h = eval_height(prog, e);
        g.S = g.P + g.h * g.n;
        return g;
    }
};

// The indexing of a level-N face's grid, in one place for every method that stores or numbers
// it: the micro-triangles (cells) by rows of the first grid coordinate i, two a step (lower,
// upper) along j, the numbering pretess and the Embree baselines decode; and the grid points
// row by row, for the methods that store a face's points (cache) or heights (hierstore).

// A cell of a level-N face as its three corners' grid counts, in the cell convention's order.
struct CellCorners {
    int g[3][3];
};

// Row i of a level-N face starts at local index i (2N - i).
inline int64_t row_start(int N, int i) { return int64_t(i) * (2 * int64_t(N) - i); }

// The cell holding local micro-triangle L (0 <= L < N^2) of a level-N face.
inline CellCorners cell_of_local(int N, int64_t L) {
    // Invert L = i (2N - i) + q: i = N - sqrt(N^2 - L), then fix rounding by one step.
    // The double sqrt is within one row of the truth: one branch-free step each way (a
    // mispredicted loop branch per hit cost more than the rest of the decode).
    int i = int(float(N) - std::sqrt(float(int64_t(N) * N - L)));  // within a row: fixed
    i = std::max(0, std::min(N - 1, i));
    i -= int(i > 0 && row_start(N, i) > L);
    i += int(i + 1 < N && row_start(N, i + 1) <= L);
    const int q = int(L - row_start(N, i));
    const int j = q / 2;
    CellCorners c;
    if (q % 2 == 0) {
        // Lower cell (i, j, k), i + j + k = N - 1.
        const int k = N - 1 - i - j;
        const int g[3][3] = {{i + 1, j, k}, {i, j + 1, k}, {i, j, k + 1}};
        std::copy(&g[0][0], &g[0][0] + 9, &c.g[0][0]);
    } else {
        // Upper cell (i, j, k), i + j + k = N - 2.
        const int k = N - 2 - i - j;
        const int g[3][3] = {{i, j + 1, k + 1}, {i + 1, j, k + 1}, {i + 1, j + 1, k}};
        std::copy(&g[0][0], &g[0][0] + 9, &c.g[0][0]);
    }
    return c;
}

// A cell (i, j) packed in 32 bits (cache's per-face cell lists), and its corners back.
inline uint32_t pack_cell(int i, int j, bool upper) {
    return (uint32_t(i) << 16) | (uint32_t(j) << 1) | uint32_t(upper);
}

// Grid counts (i, j) of the three corners of a packed cell, in cell_of_local's order.
inline void cell_corners(uint32_t code, int g[3][2]) {
    const int i = int(code >> 16), j = int((code >> 1) & 0x7fff);
    if (code & 1u) {  // upper cell: (i, j+1, k+1), (i+1, j, k+1), (i+1, j+1, k)
        g[0][0] = i, g[0][1] = j + 1;
        g[1][0] = i + 1, g[1][1] = j;
        g[2][0] = i + 1, g[2][1] = j + 1;
    } else {          // lower cell: (i+1, j, k), (i, j+1, k), (i, j, k+1)
        g[0][0] = i + 1, g[0][1] = j;
        g[1][0] = i, g[1][1] = j + 1;
        g[2][0] = i, g[2][1] = j;
    }
}

// Points of a level-N face's grid.
inline int64_t face_points(int N) { return int64_t(N + 1) * (N + 2) / 2; }

// Slot of grid point (i, j) (the third coordinate N - i - j) when a face's points are stored
// by rows of i, row i holding j = 0 .. N - i.
inline int64_t point_index(int N, int i, int j) {
    return int64_t(i) * (N + 1) - int64_t(i) * (i - 1) / 2 + j;
}

// Grid point (i, j, k) of face f at level N. On an edge shared with a face of lower level Ne,
// the displaced point S is snapped to the neighbour's nearest level-Ne point, so that edges
// between different levels conform; P and n stay this face's own (the walk's side tests use
// them).
inline GridPoint grid_point(const MeshView& m, const DispProgram& prog, int64_t f, int N, int i,
                            int j, int k) {
    return FaceGrid(m, prog, f, N).point(i, j, k);
}

}  // namespace dispbench
