// Size and range checks of everything a binding hands to the kernels, so that no caller
// (the Python layer or anyone calling an extension directly) can make a kernel read out of
// bounds, recurse without end or loop on NaN. Free of nanobind (unit-tested on its own under
// AddressSanitizer, tests/cpp/); a failed check throws std::invalid_argument, which nanobind
// turns into a Python ValueError. The Python layer (datasets/validation.py) checks the same
// things first, with the field names a user knows; these are the defence in depth.
#pragma once
#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>

#include "dispbench/displacement.hpp"
#include "dispbench/scene_data.hpp"

namespace dispbench::check {

// Largest level whose int32 level arithmetic cannot overflow: 2 N^2 < 2^31, the conforming-edge
// rounding of grid.hpp (datasets/validation.py: MAX_LEVEL).
inline constexpr int32_t kMaxLevel = 32767;

[[noreturn]] inline void fail(const std::string& msg) { throw std::invalid_argument(msg); }

inline std::string at(const char* name, int64_t i) {
    return std::string(name) + "[" + std::to_string(i) + "]";
}

// A trace call's arrays: origins and directions (n,3), t_min and t_max (n,), all finite
// except t_max (may be +inf) and t_min (may be -inf); directions non-zero; t never NaN.
inline void rays(const double* o, size_t o_size, const double* d, size_t d_size,
                 const double* t0, size_t t0_size, const double* t1, size_t t1_size) {
    const size_t n = t0_size;
    if (t1_size != n)
        fail("trace: t_max has " + std::to_string(t1_size) + " entries, t_min " +
             std::to_string(n) + " (one per ray each)");
    if (o_size != 3 * n || d_size != 3 * n)
        fail("trace: origins and directions need shape (" + std::to_string(n) +
             ", 3) (one row per t_min entry), got " + std::to_string(o_size) + " and " +
             std::to_string(d_size) + " values");
    for (size_t i = 0; i < n; ++i) {
        for (int k = 0; k < 3; ++k) {
            if (!std::isfinite(o[3 * i + k])) fail("trace: " + at("origins", int64_t(i)) + " is not finite");
            if (!std::isfinite(d[3 * i + k])) fail("trace: " + at("directions", int64_t(i)) + " is not finite");
        }
        if (d[3 * i] == 0 && d[3 * i + 1] == 0 && d[3 * i + 2] == 0)
            fail("trace: " + at("directions", int64_t(i)) + " has zero length");
        if (std::isnan(t0[i]) || std::isnan(t1[i]) || t0[i] > t1[i] || t0[i] == INFINITY)
            fail("trace: ray " + std::to_string(i) + " has an empty or NaN [t_min, t_max]");
    }
}

// A thread count: 0 (all cores) to kMaxThreads, each a real std::thread (methods/base.py).
inline constexpr int kMaxThreads = 1024;
inline void threads(int t) {
    if (t < 0 || t > kMaxThreads)
        fail("threads: must be in [0, " + std::to_string(kMaxThreads) + "] (0 = all cores), got " +
             std::to_string(t));
}

// How many parameters node kind `name` reads at p (p[0..avail)); -1 if p is too short to tell.
inline int64_t param_count(const char* name, const double* p, int64_t avail) {
    auto is = [&](const char* s) { return std::strcmp(name, s) == 0; };
    if (is("constant") || is("scale")) return 1;
    if (is("sphere")) return 4;
    if (is("sum")) return 0;
    if (is("noise")) return 6 + 256;
    if (is("smooth")) return 3;
    if (is("texture")) {
        if (avail < 2 || !(p[0] >= 1 && p[1] >= 1 && p[0] <= 1e8 && p[1] <= 1e8)) return -1;
        return 7 + int64_t(p[0]) * int64_t(p[1]);
    }
    return -1;
}

// The scene arrays as SceneData holds them. Bounds are either absent (evaluators only) or one
// per face; `tracer` requires them (the tracers read them for every face).
inline void scene(const SceneData& s, bool tracer = false) {
    if (s.vertices.size() % 3 || s.faces.size() % 3)
        fail("scene: vertices and faces need 3 columns");
    const int64_t V = int64_t(s.vertices.size() / 3), F = int64_t(s.faces.size() / 3);
    if (F == 0) fail("scene: the mesh has no faces");
    if (s.normals.size() != s.vertices.size())
        fail("scene: normals need one row per vertex (" + std::to_string(V) + ")");
    if (!s.uv.empty() && int64_t(s.uv.size()) != 6 * F)
        fail("scene: uv needs shape (" + std::to_string(F) + ", 3, 2) (one per face corner) or none");
    for (size_t i = 0; i < s.uv.size(); ++i)
        if (!std::isfinite(s.uv[i])) fail("scene: " + at("uv", int64_t(i / 6)) + " is not finite");
    for (size_t i = 0; i < s.vertices.size(); ++i) {
        if (!std::isfinite(s.vertices[i])) fail("scene: " + at("vertices", int64_t(i / 3)) + " is not finite");
        if (!std::isfinite(s.normals[i])) fail("scene: " + at("normals", int64_t(i / 3)) + " is not finite");
    }
    for (size_t i = 0; i < s.faces.size(); ++i)
        if (s.faces[i] < 0 || s.faces[i] >= V)
            fail("scene: " + at("faces", int64_t(i / 3)) + " has vertex index " +
                 std::to_string(s.faces[i]) + " outside [0, " + std::to_string(V) + ")");
    const bool has_h = !s.h_lo.empty() || !s.h_hi.empty();
    if (has_h || tracer) {
        if (int64_t(s.h_lo.size()) != F || int64_t(s.h_hi.size()) != F)
            fail("scene: h_lo and h_hi need one entry per face (" + std::to_string(F) + ")");
        for (int64_t f = 0; f < F; ++f)
            if (!std::isfinite(s.h_lo[f]) || !std::isfinite(s.h_hi[f]) || s.h_lo[f] > s.h_hi[f])
                fail("scene: face " + std::to_string(f) + " has a non-finite or empty [h_lo, h_hi]");
    }
    // The program: a tree whose children come after their parent (compile_spec is
    // breadth-first), so evaluation always terminates; every offset within its array.
    const int64_t K = int64_t(s.kind.size()), P = int64_t(s.params.size());
    const int64_t C = int64_t(s.children.size());
    if (K == 0) fail("program: no nodes");
    if (int64_t(s.param_off.size()) != K || int64_t(s.child_off.size()) != K ||
        int64_t(s.child_count.size()) != K)
        fail("program: kind, param_off, child_off and child_count need one entry per node");
    for (int64_t k = 0; k < K; ++k) {
        const int32_t t = s.kind[k];
        if (t < 0 || t >= kNumTypes) fail("program: " + at("kind", k) + " is not a known type");
        const int64_t po = s.param_off[k];
        if (po < 0 || po > P) fail("program: " + at("param_off", k) + " is outside params");
        const int64_t need = param_count(kTypes[t].name, s.params.data() + po, P - po);
        if (need < 0 || po + need > P)
            fail("program: node " + std::to_string(k) + " (" + kTypes[t].name +
                 ") reads past the end of params");
        const int64_t co = s.child_off[k], cc = s.child_count[k];
        if (co < 0 || cc < 0 || co + cc > C)
            fail("program: " + at("child_off", k) + " / child_count lie outside children");
        for (int64_t j = co; j < co + cc; ++j)
            if (s.children[j] <= k || s.children[j] >= K)
                fail("program: node " + std::to_string(k) + " has child " +
                     std::to_string(s.children[j]) + ", not a later node");
        if (std::strcmp(kTypes[t].name, "smooth") == 0) {
            // Offsets of the mesh tables (positions, normals, faces) it reads.
            const double* q = s.params.data() + po;
            const int64_t sizes[3] = {3 * V, 3 * V, 3 * F};
            for (int i = 0; i < 3; ++i)
                if (!(q[i] >= 0 && q[i] + double(sizes[i]) <= double(P)))
                    fail("program: node " + std::to_string(k) + " (smooth) has mesh tables "
                         "outside params");
            const double* tf = s.params.data() + int64_t(q[2]);
            for (int64_t i = 0; i < 3 * F; ++i)
                if (!(tf[i] >= 0 && tf[i] < double(V)))
                    fail("program: node " + std::to_string(k) + " (smooth): its face table "
                         "holds a vertex index outside [0, V)");
        }
    }
}

// A tracer's levels N (one per face of the scene, each in [1, kMaxLevel]).
inline void levels(const int32_t* N, size_t n, int64_t num_faces) {
    if (int64_t(n) != num_faces)
        fail("scene: N needs one level per face (" + std::to_string(num_faces) + ")");
    for (int64_t f = 0; f < num_faces; ++f)
        if (N[f] < 1 || N[f] > kMaxLevel)
            fail("scene: " + at("N", f) + " = " + std::to_string(N[f]) + " is outside [1, " +
                 std::to_string(kMaxLevel) + "]");
}

// Arguments of eval_heights: one face id in [0, F) and one (a, b, c) row per query.
inline void heights(int64_t num_faces, const int32_t* face_ids, size_t n_ids, size_t bary_size) {
    if (bary_size != 3 * n_ids)
        fail("eval_heights: bary needs shape (" + std::to_string(n_ids) + ", 3), got " +
             std::to_string(bary_size) + " values");
    for (size_t i = 0; i < n_ids; ++i)
        if (face_ids[i] < 0 || face_ids[i] >= num_faces)
            fail("eval_heights: " + at("face_ids", int64_t(i)) + " = " +
                 std::to_string(face_ids[i]) + " is outside [0, " + std::to_string(num_faces) + ")");
}

// pretess's hit mapping: face_offset must be the prefix sum of N^2 over the faces.
inline void face_offsets(const int64_t* fo, size_t fo_size, const int32_t* levels, size_t F) {
    if (fo_size != F + 1) fail("pretess: face_offset needs one entry per face plus one");
    if (fo[0] != 0) fail("pretess: face_offset[0] must be 0");
    for (size_t f = 0; f < F; ++f) {
        if (levels[f] < 1 || levels[f] > kMaxLevel)
            fail("pretess: " + at("levels", int64_t(f)) + " is outside [1, " + std::to_string(kMaxLevel) + "]");
        if (fo[f + 1] - fo[f] != int64_t(levels[f]) * levels[f])
            fail("pretess: face_offset[" + std::to_string(f + 1) + "] is not face_offset[" +
                 std::to_string(f) + "] + levels[" + std::to_string(f) + "]^2");
    }
}

}  // namespace dispbench::check
