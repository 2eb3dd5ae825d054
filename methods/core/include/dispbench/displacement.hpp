// The displacement evaluators: one (eval, bound) pair per spec type, dispatched by node kind.
// To add a type: write its two functions in displacement/<type>.hpp, add one row to kTypes
// below, and one entry to dispbench/datasets/displacement.py (SPEC_TYPES).
#pragma once
#include <algorithm>
#include <cstring>

#include "displacement/combinators.hpp"
#include "displacement/constant.hpp"
#include "displacement/noise.hpp"
#include "displacement/program.hpp"
#include "displacement/smooth.hpp"
#include "displacement/sphere.hpp"
#include "displacement/texture.hpp"
#include "mesh.hpp"

namespace dispbench {

struct DispType {
    const char* name;
    double (*eval)(const DispProgram&, int, const EvalPoint&);
    Interval (*bound)(const DispProgram&, int, const TriCtx&);
};

// The row index is the kind id that compiled programs carry; Python reads the names from here.
inline constexpr DispType kTypes[] = {
    {"constant", disp::constant_eval, disp::constant_bound},
    {"sphere", disp::sphere_eval, disp::sphere_bound},
    {"sum", disp::sum_eval, disp::sum_bound},
    {"scale", disp::scale_eval, disp::scale_bound},
    {"noise", disp::noise_eval, disp::noise_bound},
    {"texture", disp::texture_eval, disp::texture_bound},
    {"smooth", disp::smooth_eval, disp::smooth_bound},
};
inline constexpr int kNumTypes = int(sizeof(kTypes) / sizeof(kTypes[0]));

inline double eval_node(const DispProgram& prog, int node, const EvalPoint& e) {
    return kTypes[prog.kind[node]].eval(prog, node, e);
}
inline Interval bound_node(const DispProgram& prog, int node, const TriCtx& tri) {
    return kTypes[prog.kind[node]].bound(prog, node, tri);
}
inline double eval_height(const DispProgram& prog, const EvalPoint& e) { return eval_node(prog, 0, e); }

inline TriCtx tri_ctx(const MeshView& m, int64_t f) {
    TriCtx t;
    for (int c = 0; c < 3; ++c) {
        int32_t v = m.corner(f, c);
        t.p[c] = m.p(v);
        t.n[c] = m.n(v);
        t.uv[c][0] = m.uv ? m.uv[6 * f + 2 * c] : 0.0;
        t.uv[c][1] = m.uv ? m.uv[6 * f + 2 * c + 1] : 0.0;
    }
    t.has_uv = m.uv != nullptr;
    t.face = f;
    return t;
}

// Bound of face f's displacement over every uv its grid points take: its own corner uvs inside,
// and on its edges and vertices those of the lowest-index face there (grid.hpp), which differ
// from its own across a uv seam.
inline Interval face_bound(const MeshView& m, const DispProgram& prog, int64_t f) {
    const TriCtx own = tri_ctx(m, f);
    Interval r = bound_node(prog, 0, own);
    if (!m.uv) return r;
    auto widen = [&](const TriCtx& t) {
        for (int c = 0; c < 3; ++c)
            if (t.uv[c][0] != own.uv[c][0] || t.uv[c][1] != own.uv[c][1]) {
                Interval b = bound_node(prog, 0, t);
                r = {std::min(r.lo, b.lo), std::max(r.hi, b.hi)};
                return;
            }
    };
    auto set_uv = [&](TriCtx& t, int c, int64_t g) {
        const double* u = m.corner_uv(g, m.corner(f, c));
        t.uv[c][0] = u[0], t.uv[c][1] = u[1];
    };
    for (int edge = 0; edge < 3; ++edge) {
        TriCtx t = own;
        for (int c = 0; c < 3; ++c)
            if (c != edge) set_uv(t, c, m.uv_edge_face[3 * f + edge]);
        widen(t);
    }
    TriCtx t = own;
    for (int c = 0; c < 3; ++c) set_uv(t, c, m.uv_vertex_face[m.corner(f, c)]);
    widen(t);
    return r;
}

}  // namespace dispbench
