// A displacement spec compiled to a flat tree of nodes (built in Python by
// dispbench.datasets.displacement.compile_spec). Evaluated by the same code for every method,
// so that `direct`, `pretess` and `march` see identical heights.
#pragma once
#include <cstdint>

#include "../vec.hpp"

namespace dispbench {

struct DispProgram {
    const int32_t* kind = nullptr;        // (K,) type id of each node; node 0 is the root
    const int32_t* param_off = nullptr;   // (K,) offset of the node's parameters in `params`
    const int32_t* child_off = nullptr;   // (K,) offset of the node's children in `children`
    const int32_t* child_count = nullptr; // (K,)
    const int32_t* children = nullptr;
    const double* params = nullptr;
    int32_t num_nodes = 0;
    // The tracer's internal frame (methods/core/src/tracer_binding.hpp): lengths there are
    // `frame_scale` (a power of two) times the user's. eval_height maps the point back to the
    // user's frame (exactly: a power of two) and its height into the internal one, so the
    // displacement is the user's bit for bit; 1 everywhere outside the tracers.
    double frame_scale = 1.0, frame_unscale = 1.0;

    const double* par(int node) const { return params + param_off[node]; }
};

// Where the displacement is evaluated. Grid points on a base edge are described canonically
// (the edge's lower vertex index first), so both faces sharing the edge pass identical values.
struct EvalPoint {
    V3 P;             // base point
    V3 n;             // interpolated normal, not renormalised
    double bary[3];   // barycentrics with respect to tri.p[0..2]
    double uv[2];     // interpolated uv (0 when the mesh has none)
    int64_t face;
};

// The base triangle a bound is computed for; the same order as EvalPoint::bary.
struct TriCtx {
    V3 p[3];
    V3 n[3];
    double uv[3][2];
    bool has_uv;
    int64_t face;
};

struct Interval {
    double lo, hi;
};

inline EvalPoint make_point(const TriCtx& tri, double a, double b, double c) {
    EvalPoint e;
    e.P = a * tri.p[0] + b * tri.p[1] + c * tri.p[2];
    e.n = a * tri.n[0] + b * tri.n[1] + c * tri.n[2];
    e.bary[0] = a;
    e.bary[1] = b;
    e.bary[2] = c;
    e.uv[0] = a * tri.uv[0][0] + b * tri.uv[1][0] + c * tri.uv[2][0];
    e.uv[1] = a * tri.uv[0][1] + b * tri.uv[1][1] + c * tri.uv[2][1];
    e.face = tri.face;
    return e;
}

}  // namespace dispbench
