// The displacement evaluators: one (eval, box) pair per spec type, dispatched by node kind.
// To add a type: the one recipe is docs/adding_a_displacement.md (its DispKind enumerator
// appended in kTypes' order, its two functions in displacement/<type>.hpp, one case to each
// switch below, its parameter count in checks.hpp, SPEC_TYPES in datasets/displacement.py).
//
// Per-face bounds (face_bound). [h_lo, h_hi] contains h(beta) for every point beta of the face:
// the branch and bound of interval.hpp over the types' rigorous enclosures (exact for
// constant; D2 interval arithmetic with the mean-value form for sphere and smooth; per-octave
// interpolation margins from the Lipschitz and Hessian constants for noise; exact per texel
// cell for texture; interval sums and products for sum and scale).
//
// Why no extra margin is needed for the micro-triangles, at any N (uniform or per face, with
// snapped edge points). A micro-triangle's corners are Y_i = P(beta_i) + h_i n(beta_i) with
// beta_i in the face and h_i a height of the displacement at a point of the face, so h_i is in
// [h_lo, h_hi]. Let Pi(h) be the plane of the flat level triangle T(h) with corners
// p_q + h n_q and unit normal u(h) (oriented with the face), s_h(Y) = u(h).(Y - p_0 - h n_0)
// the signed distance to it. P(beta) + h n(beta) = sum_q beta_q (p_q + h n_q) lies in Pi(h),
// so s_h(Y_i) = (h_i - h) u(h).n(beta_i), and since s_h is affine, a point X = sum lambda_i Y_i
// of the micro-triangle has s_h(X) = sum lambda_i (h_i - h) u(h).n(beta_i). If the shell is
// transversal, u(h).n_q > 0 for the three vertex normals and every h in [h_lo, h_hi] (hence
// u(h).n(beta) > 0 for every beta in the face), then s_h(X) < 0 for h > max h_i and > 0 for
// h < min h_i: the shell height h_x of X (X in Pi(h_x)) lies in [min h_i, max h_i], so in
// [h_lo, h_hi]; the micro-surface also lies in the convex hull of the six shell corners. So
// the bounds of the continuous h suffice for the micro-surface with zero margin; twisted
// normals move a micro-triangle point's base barycentrics (possibly across the face's side
// walls), never its height out of range. Transversality is the shell's own validity condition
// (the level triangles do not fold over the normals); Scene pads the bounds by 1e-7 of the
// scene size plus 1e-6 of their width for the rounding of grid points.
#pragma once
#include <algorithm>
#include <cstring>

#include "displacement/combinators.hpp"
#include "displacement/constant.hpp"
#include "displacement/interval.hpp"
#include "displacement/noise.hpp"
#include "displacement/program.hpp"
#include "displacement/smooth.hpp"
#include "displacement/sphere.hpp"
#include "displacement/texture.hpp"
#include "mesh.hpp"

namespace dispbench {

enum DispKind : int32_t { kConstant, kSphere, kSum, kScale, kNoise, kTexture, kSmooth };

struct DispType {
    const char* name;
};

// The row index is the kind id that compiled programs carry; Python reads the names from here.
inline constexpr DispType kTypes[] = {
    {"constant"}, {"sphere"}, {"sum"}, {"scale"}, {"noise"}, {"texture"}, {"smooth"},
};
inline constexpr int kNumTypes = int(sizeof(kTypes) / sizeof(kTypes[0]));

// A switch rather than a table of function pointers, so that the evaluators inline.
inline double eval_node(const DispProgram& prog, int node, const EvalPoint& e) {
    switch (prog.kind[node]) {
        case kConstant: return disp::constant_eval(prog, node, e);
        case kSphere: return disp::sphere_eval(prog, node, e);
        case kSum: return disp::sum_eval(prog, node, e);
        case kScale: return disp::scale_eval(prog, node, e);
        case kNoise: return disp::noise_eval(prog, node, e);
        case kTexture: return disp::texture_eval(prog, node, e);
        case kSmooth: return disp::smooth_eval(prog, node, e);
    }
    return NAN;  // unreachable: kinds are validated when the program is compiled
}

inline disp::Iv box_node(const DispProgram& prog, int node, const TriCtx& tri,
                         const disp::SubTri& s) {
    switch (prog.kind[node]) {
        case kConstant: return disp::constant_box(prog, node, tri, s);
        case kSphere: return disp::sphere_box(prog, node, tri, s);
        case kSum: return disp::sum_box(prog, node, tri, s);
        case kScale: return disp::scale_box(prog, node, tri, s);
        case kNoise: return disp::noise_box(prog, node, tri, s);
        case kTexture: return disp::texture_box(prog, node, tri, s);
        case kSmooth: return disp::smooth_box(prog, node, tri, s);
    }
    return disp::iv_entire();
}

// The height at e in the program's frame: the user's height, or with a tracer's internal frame
// (DispProgram::frame_scale) the user's height at the user's point, scaled (exact: powers of 2).
inline double eval_height(const DispProgram& prog, const EvalPoint& e) {
    if (prog.frame_scale == 1.0) return eval_node(prog, 0, e);
    EvalPoint u = e;
    u.P = prog.frame_unscale * e.P;
    return prog.frame_scale * eval_node(prog, 0, u);
}

// Rough cost of one enclosure of the node's subtree, in microseconds on one core (measured on
// the project's VM): the D2 smooth formulas dominate.
inline double box_cost_us(const DispProgram& prog, int node) {
    switch (prog.kind[node]) {
        case kSmooth: return 10.0;
        case kSphere: return 2.0;
        case kNoise: return 0.12 * prog.par(node)[2];
        case kTexture: return 0.5;
        case kSum:
        case kScale: {
            double c = 0.05;
            for (int k = 0; k < prog.child_count[node]; ++k)
                c += box_cost_us(prog, prog.children[prog.child_off[node] + k]);
            return c;
        }
        default: return 0.05;
    }
}

// Refinement budget per face for a scene of F faces: about 1 s of enclosures in all on one
// core (a scene is built often: every test and suite row builds its own), between 1 (the root
// enclosure alone) and 20000 per face. Deterministic (no timing); the bound is conservative
// with any budget, only less tight with a small one.
inline disp::RefineOptions face_bound_options(const DispProgram& prog, int64_t num_faces) {
    disp::RefineOptions o;
    const double per_face = 1e6 / (double(std::max<int64_t>(num_faces, 1)) * box_cost_us(prog, 0));
    o.max_boxes = int(std::clamp(per_face, 1.0, 20000.0));
    return o;
}

// Conservative [h_lo, h_hi] of the displacement over the face (see the top of this file).
inline Interval face_bound(const DispProgram& prog, const TriCtx& tri,
                           const disp::RefineOptions& opt = {}, bool* proven = nullptr) {
    auto point = [&](const double* b) { return eval_height(prog, make_point(tri, b[0], b[1], b[2])); };
    auto box = [&](const disp::SubTri& s) { return box_node(prog, 0, tri, s); };
    Interval seen;
    Interval r = disp::refine_bound(point, box, opt, &seen);
    // Where the enclosures have not converged within the budget (unbounded, or more than 4x
    // the attained range: smooth's wide boxes on thin, twisted faces), the sampled estimate
    // is used instead when it is narrower: not a proof; reported through `proven`.
    // Only smooth has this problem; the other types' proven bounds are always kept.
    bool ok = std::isfinite(r.lo) && std::isfinite(r.hi);
    bool has_smooth = false;
    for (int k = 0; k < prog.num_nodes; ++k) has_smooth |= prog.kind[k] == kSmooth;
    if (!ok || (has_smooth && r.hi - r.lo > 4.0 * (seen.hi - seen.lo))) {
        Interval e = disp::sampled_bound(point);
        if (!ok || e.hi - e.lo < r.hi - r.lo) r = e, ok = false;
    }
    if (proven) *proven = ok;
    return r;
}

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
inline Interval face_bound(const MeshView& m, const DispProgram& prog, int64_t f,
                           const disp::RefineOptions& opt = {}, bool* proven = nullptr) {
    const TriCtx own = tri_ctx(m, f);
    Interval r = face_bound(prog, own, opt, proven);
    if (!m.uv) return r;
    auto widen = [&](const TriCtx& t) {
        for (int c = 0; c < 3; ++c)
            if (t.uv[c][0] != own.uv[c][0] || t.uv[c][1] != own.uv[c][1]) {
                bool ok = true;
                Interval b = face_bound(prog, t, opt, &ok);
                if (proven) *proven = *proven && ok;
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
