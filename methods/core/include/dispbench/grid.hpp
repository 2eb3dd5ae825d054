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
    V3 S;            // displaced point P + h n
    double bary[3];  // barycentrics in the face's corner order
    double h;
};

// Computes grid point (i, j, k) of face f at level N. A point on a base edge is interpolated
// from the edge's two mesh vertices with the lower vertex index first, so that both faces
// sharing the edge get bitwise-identical P, n, uv and h: the micro-surface has no cracks.
inline GridPoint grid_point(const MeshView& m, const DispProgram& prog, int64_t f, int N, int i,
                            int j, int k) {
    const int c[3] = {i, j, k};
    const int32_t v[3] = {m.corner(f, 0), m.corner(f, 1), m.corner(f, 2)};
    GridPoint g;
    EvalPoint e;
    const double invN = 1.0 / N;
    int zeros = (i == 0) + (j == 0) + (k == 0);
    if (zeros >= 1) {
        // On an edge (or a vertex): the two corners with a non-zero count, lower index first.
        int a, b;
        if (zeros == 2) {
            a = b = (i != 0) ? 0 : (j != 0 ? 1 : 2);  // a vertex: both ends are that corner
        } else {
            a = (i == 0) ? 1 : 0;
            b = (k == 0) ? 1 : 2;
        }
        if (v[a] > v[b]) std::swap(a, b);
        double wa = c[a] * invN, wb = c[b] * invN;
        if (zeros == 2) wa = 1.0, wb = 0.0;
        V3 pa = m.p(v[a]), pb = m.p(v[b]), na = m.n(v[a]), nb = m.n(v[b]);
        e.P = wa * pa + wb * pb;
        e.n = wa * na + wb * nb;
        e.uv[0] = m.uv ? wa * m.uv[2 * v[a]] + wb * m.uv[2 * v[b]] : 0.0;
        e.uv[1] = m.uv ? wa * m.uv[2 * v[a] + 1] + wb * m.uv[2 * v[b] + 1] : 0.0;
    } else {
        double w[3] = {i * invN, j * invN, k * invN};
        e.P = w[0] * m.p(v[0]) + w[1] * m.p(v[1]) + w[2] * m.p(v[2]);
        e.n = w[0] * m.n(v[0]) + w[1] * m.n(v[1]) + w[2] * m.n(v[2]);
        e.uv[0] = m.uv ? w[0] * m.uv[2 * v[0]] + w[1] * m.uv[2 * v[1]] + w[2] * m.uv[2 * v[2]] : 0.0;
        e.uv[1] = m.uv ? w[0] * m.uv[2 * v[0] + 1] + w[1] * m.uv[2 * v[1] + 1] +
                             w[2] * m.uv[2 * v[2] + 1]
                       : 0.0;
    }
    for (int q = 0; q < 3; ++q) e.bary[q] = c[q] * invN;
    e.face = f;
    g.P = e.P;
    g.n = e.n;
    for (int q = 0; q < 3; ++q) g.bary[q] = e.bary[q];
    g.h = eval_height(prog, e);
    g.S = g.P + g.h * g.n;
    return g;
}

}  // namespace dispbench
