// Explicit level-N micro-surface of a whole mesh (the `pretess` strategy): welded float32
// vertices and int32 triangles for Embree, plus the decoding of a micro-triangle id back to its
// base face and cell. Every point comes from grid_point (grid.hpp), so this is the very surface
// `direct` intersects, rounded to float32.
//
// Vertex numbering: the V base vertices first, then the interior points of each distinct
// (edge, level) pair, then each face's interior points. A point on a base edge is keyed by
// (lower vertex, higher vertex, level, step from the lower vertex), so both faces of an edge
// share it; faces whose levels differ get separate edge points (no weld, see grid.hpp for
// conforming levels).
//
// Micro-triangle numbering: face f owns [face_offset[f], face_offset[f + 1]), N_f^2 of them,
// in rows of constant first grid index i (row i: 2 (N - i) - 1 cells, lower and upper cells
// interleaved, lower first), so the local index alone gives the cell: nothing per triangle is
// stored for the mapping.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <immintrin.h>
#include <limits>
#include <stdexcept>
#include <vector>

#include "dispbench/displacement.hpp"
#include "dispbench/grid.hpp"
#include "dispbench/mesh.hpp"
#include "dispbench/parallel.hpp"
#include "dispbench/simd.hpp"
#include "hit.hpp"
#include "ray.hpp"

namespace dispbench {

// The welded micro-surface in double (every point is grid_point's S, bitwise), so that the
// float32 image Embree takes can be made in any frame (world_f32, EmbreeFrame) and a hit can be
// recomputed in double on the stored points without evaluating the displacement again.
struct Tessellation {
    std::vector<double> points;        // (num_vertices, 3), world coordinates, double
    std::vector<uint8_t> used;         // (num_vertices,) 0 for an unreferenced base vertex
    std::vector<int32_t> indices;      // (num_triangles, 3), wound like the base face
    std::vector<int64_t> face_offset;  // (F + 1,) first micro-triangle of each face
    int64_t num_vertices() const { return int64_t(points.size() / 3); }
    int64_t num_triangles() const { return int64_t(indices.size() / 3); }
};

// Base face and barycentrics (b, c) of a point with Embree weights (u, v) on micro-triangle id.
inline void micro_to_base(const int64_t* face_offset, int64_t num_faces, const int32_t* levels,
                          int64_t id, double u, double v, int32_t& face, double& b, double& c) {
    const int64_t f = int64_t(std::upper_bound(face_offset, face_offset + num_faces + 1, id) -
                              face_offset) - 1;
    const int N = levels[f];
    const CellCorners cc = cell_of_local(N, id - face_offset[f]);
    const double w[3] = {1.0 - u - v, u, v};
    double s1 = 0, s2 = 0;
    for (int m = 0; m < 3; ++m) {
        s1 += w[m] * cc.g[m][1];
        s2 += w[m] * cc.g[m][2];
    }
    face = int32_t(f);
    b = s1 / N;
    c = s2 / N;
}

// Micro-triangles and welded vertices of a mesh at the levels in m.N (sizes before allocation).
struct TessSize {
    int64_t vertices = 0, triangles = 0;
};

namespace detail {

// One face side, for grouping shared edges: key (lo, hi, N), then the slot 3 f + e.
struct EdgeRec {
    int32_t lo, hi, N;
    int64_t slot;
    bool operator<(const EdgeRec& o) const {
        if (lo != o.lo) return lo < o.lo;
        if (hi != o.hi) return hi < o.hi;
        if (N != o.N) return N < o.N;
        return slot < o.slot;
    }
    bool same_edge(const EdgeRec& o) const { return lo == o.lo && hi == o.hi && N == o.N; }
};

// Local edge e of a face joins corners (e, e + 1 mod 3); its points have count 0 at the third.
constexpr int kEdgeA[3] = {0, 1, 2};
constexpr int kEdgeB[3] = {1, 2, 0};

struct Layout {
    std::vector<int64_t> edge_first;  // per slot 3 f + e: global id of the edge's step-1 point
    std::vector<uint8_t> edge_owner;  // per slot: this face writes the edge's points
    std::vector<int32_t> vert_owner;  // per base vertex: the face that writes it
    std::vector<int64_t> face_first;  // per face: global id of its first interior point
    int64_t num_vertices = 0;
};

inline Layout layout(const MeshView& m) {
    const int64_t F = m.num_faces;
    Layout L;
    std::vector<EdgeRec> recs(size_t(3 * F));
    for (int64_t f = 0; f < F; ++f)
        for (int e = 0; e < 3; ++e) {
            int32_t a = m.corner(f, kEdgeA[e]), b = m.corner(f, kEdgeB[e]);
            recs[size_t(3 * f + e)] = {std::min(a, b), std::max(a, b), m.N[f], 3 * f + e};
        }
    std::sort(recs.begin(), recs.end());
    L.edge_first.assign(size_t(3 * F), 0);
    L.edge_owner.assign(size_t(3 * F), 0);
    int64_t next = m.num_vertices;
    for (size_t r = 0; r < recs.size(); ++r) {
        const bool first = r == 0 || !recs[r].same_edge(recs[r - 1]);
        if (first) {
            L.edge_owner[size_t(recs[r].slot)] = 1;
            L.edge_first[size_t(recs[r].slot)] = next;
            next += recs[r].N - 1;
        } else {
            L.edge_first[size_t(recs[r].slot)] = L.edge_first[size_t(recs[r - 1].slot)];
        }
    }
    L.vert_owner.assign(size_t(m.num_vertices), -1);
    for (int64_t f = F - 1; f >= 0; --f)
        for (int q = 0; q < 3; ++q) L.vert_owner[size_t(m.corner(f, q))] = int32_t(f);
    L.face_first.resize(size_t(F));
    for (int64_t f = 0; f < F; ++f) {
        const int64_t N = m.N[f];
        L.face_first[size_t(f)] = next;
        next += (N - 1) * (N - 2) / 2;
    }
    L.num_vertices = next;
    return L;
}

// Global vertex id of grid point (i, j, k) of face f at level N.
inline int64_t vertex_id(const MeshView& m, const Layout& L, int64_t f, int N, int i, int j,
                         int k) {
    const int c[3] = {i, j, k};  // k = N - i - j, kept for the edge and vertex cases
    const int zeros = (i == 0) + (j == 0) + (k == 0);
    if (zeros == 2) return m.corner(f, i != 0 ? 0 : (j != 0 ? 1 : 2));
    if (zeros == 1) {
        // The edge opposite the zero corner: corner z = 0 -> edge 1, 1 -> edge 2, 2 -> edge 0.
        const int z = (i == 0) ? 0 : (j == 0 ? 1 : 2);
        const int e = (z + 1) % 3;
        const int ca = kEdgeA[e], cb = kEdgeB[e];
        const int hi_corner = m.corner(f, ca) > m.corner(f, cb) ? ca : cb;
        return L.edge_first[size_t(3 * f + e)] + (c[hi_corner] - 1);
    }
    // Interior: rows i = 1 .. N - 2, row i holding j = 1 .. N - 1 - i.
    const int64_t before = int64_t(i - 1) * (N - 1) - int64_t(i - 1) * i / 2;
    return L.face_first[size_t(f)] + before + (j - 1);
}

// Does face f write grid point (i, j, k)? Exactly one face writes each welded point.
inline bool writes_point(const MeshView& m, const Layout& L, int64_t f, int i, int j, int k) {
    const int zeros = (i == 0) + (j == 0) + (k == 0);
    if (zeros == 2) return L.vert_owner[size_t(m.corner(f, i != 0 ? 0 : (j != 0 ? 1 : 2)))] == f;
    if (zeros == 1) {
        const int z = (i == 0) ? 0 : (j == 0 ? 1 : 2);
        return L.edge_owner[size_t(3 * f + (z + 1) % 3)] != 0;
    }
    return true;
}

}  // namespace detail

// Builds the welded level-N micro-surface with the vertex layout already computed (a refiner
// keeps it to find the vertices of a micro-triangle from its id).
inline Tessellation tessellate(const MeshView& m, const DispProgram& prog, int threads,
                               const detail::Layout& L) {
    const int64_t F = m.num_faces;
    Tessellation T;
    T.face_offset.resize(size_t(F + 1));
    T.face_offset[0] = 0;
    for (int64_t f = 0; f < F; ++f) T.face_offset[size_t(f + 1)] =
        T.face_offset[size_t(f)] + int64_t(m.N[f]) * m.N[f];
    const int64_t nt = T.face_offset[size_t(F)];
    if (L.num_vertices > std::numeric_limits<int32_t>::max() ||
        nt > std::numeric_limits<int32_t>::max())
        throw std::length_error("tessellate: more than 2^31 - 1 vertices or micro-triangles");
    // Unreferenced base vertices stay at the origin (used = 0); Embree never reads them.
    T.points.assign(size_t(3 * L.num_vertices), 0.0);
    T.used.assign(size_t(L.num_vertices), 1);
    for (int64_t v = 0; v < m.num_vertices; ++v)
        if (L.vert_owner[size_t(v)] < 0) T.used[size_t(v)] = 0;
    T.indices.resize(size_t(3 * nt));

    // Faces are the work items; a chunk holds about 4096 micro-triangles.
    int64_t mean = std::max<int64_t>(1, nt / std::max<int64_t>(1, F));
    const int64_t chunk = std::max<int64_t>(1, 4096 / mean);
    parallel_for(F, threads, [&](int64_t fb, int64_t fe, int) {
        for (int64_t f = fb; f < fe; ++f) {
            const int N = m.N[f];
            const FaceGrid fg(m, prog, f, N);
            // Grid points this face owns, displaced by the shared evaluator.
            for (int i = 0; i <= N; ++i)
                for (int j = 0; j <= N - i; ++j) {
                    const int k = N - i - j;
                    if (!detail::writes_point(m, L, f, i, j, k)) continue;
                    const GridPoint g = fg.point(i, j, k);
                    double* out = &T.points[size_t(3 * detail::vertex_id(m, L, f, N, i, j, k))];
                    out[0] = g.S.x;
                    out[1] = g.S.y;
                    out[2] = g.S.z;
                }
            // Cells in the local order that cell_of_local decodes.
            int32_t* tri = &T.indices[size_t(3 * T.face_offset[size_t(f)])];
            const int64_t n2 = int64_t(N) * N;
            for (int64_t l = 0; l < n2; ++l) {
                const CellCorners cc = cell_of_local(N, l);
                for (int q = 0; q < 3; ++q)
                    tri[3 * l + q] = int32_t(
                        detail::vertex_id(m, L, f, N, cc.g[q][0], cc.g[q][1], cc.g[q][2]));
            }
        }
    }, chunk);
    return T;
}

// Builds the welded level-N micro-surface (levels per face in m.N) over `threads` threads.
inline Tessellation tessellate(const MeshView& m, const DispProgram& prog, int threads) {
    return tessellate(m, prog, threads, detail::layout(m));
}


// ---- pretess's float32 frame, Embree rays, the hit decode and the refinement ----

// The per-ray conversion and decode are inlined into their loops: called out of line, each
// call spilled the ray to the stack and reloaded every captured pointer (a third of their time
// at about 25 ns per ray, measured in harness/tools/pretess_overhead.py's breakdown).
//
// Embree is float32. Its image of the micro-surface is taken in a frame centred on the
// micro-surface's bounding box and scaled by a power of two (exact) to a half-extent in
// [0.5, 1): the image's rounding is then 2^-24 of the scene's size at any scale (1e-19 or 1e15)
// and any position. Each ray's origin is moved along the ray to just before the box (fma: one
// rounding of the exact o + s d), so that the float32 origin is near the scene too, however far
// the double origin is; Embree's t (a length in the frame) is mapped back to the ray's t in
// double, t = s + scale * t_embree / |d|.
struct EmbreeFrame {
    double centre[3] = {0, 0, 0};
    double scale = 1, inv_scale = 1;  // world = centre + scale * frame
    double lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};  // the padded box (world coordinates)
    double radius = 0;  // the padded box's half-diagonal (world units)
    double near = 0;    // origins with a larger |o|_inf are moved with fma (embree_ray)
    // Rays from within this many frame units of the centre (and starting there) keep their
    // start: their float32 origin is rounded to 2^-24 of at most this (embree_ray).
    double close = 4;
};

// Box padding in frame units (the half-extent is 0.5 to 1): far above the float32 rounding of
// the image (2^-24) and the double rounding of a slab test.
constexpr double kFramePad = 1.0 / 1024;

// The frame of a tessellation's used points; invalid_argument for a non-finite or a
// single-point micro-surface.
inline EmbreeFrame frame_of(const Tessellation& T) {
    const double inf = std::numeric_limits<double>::infinity();
    double lo[3] = {inf, inf, inf}, hi[3] = {-inf, -inf, -inf};
    const int64_t nv = T.num_vertices();
    for (int64_t v = 0; v < nv; ++v) {
        if (!T.used[size_t(v)]) continue;
        for (int k = 0; k < 3; ++k) {
            const double x = T.points[size_t(3 * v + k)];
            lo[k] = std::min(lo[k], x);
            hi[k] = std::max(hi[k], x);
        }
    }
    double ext = 0;
    EmbreeFrame F;
    for (int k = 0; k < 3; ++k) {
        if (!(std::isfinite(lo[k]) && std::isfinite(hi[k])))
            throw std::invalid_argument("pretess: the micro-surface has non-finite points");
        F.centre[k] = 0.5 * lo[k] + 0.5 * hi[k];
        ext = std::max(ext, 0.5 * hi[k] - 0.5 * lo[k]);
    }
    if (!(ext > 0))
        throw std::invalid_argument("pretess: the micro-surface is a single point");
    int e = 0;
    std::frexp(ext, &e);  // ext in [2^(e-1), 2^e)
    F.scale = std::ldexp(1.0, e);
    F.inv_scale = std::ldexp(1.0, -e);
    const double pad = kFramePad * F.scale;
    double r2 = 0, c_inf = 0;
    for (int k = 0; k < 3; ++k) {
        F.lo[k] = lo[k] - pad;
        F.hi[k] = hi[k] + pad;
        r2 += (0.5 * F.hi[k] - 0.5 * F.lo[k]) * (0.5 * F.hi[k] - 0.5 * F.lo[k]);
        c_inf = std::max(c_inf, std::fabs(F.centre[k]));
    }
    // Rounded up by a relative 2^-40: the sphere holds the box whatever the rounding.
    F.radius = std::sqrt(r2) * (1 + 0x1p-40);
    // Within 8 (|centre| + scale), o + RN(s d) errs by a few 2^-53 of the scene's coordinates
// (t is s + t_scale t_embree, exact in s: only Embree's float32 start moves by that).
    F.near = 8 * (c_inf + F.scale);
    return F;
}

// float32 image of the points in frame F (unused points at the frame's origin).
inline std::vector<float> frame_image(const Tessellation& T, const EmbreeFrame& F) {
    const int64_t nv = T.num_vertices();
    std::vector<float> out(size_t(3 * nv), 0.0f);
    for (int64_t v = 0; v < nv; ++v) {
        if (!T.used[size_t(v)]) continue;
        for (int k = 0; k < 3; ++k)
            out[size_t(3 * v + k)] =
                float((T.points[size_t(3 * v + k)] - F.centre[k]) * F.inv_scale);
    }
    return out;
}

// Micro-triangles whose float32 image merges two corners that are distinct in double (the
// image cannot hold the triangle: the scene spans too many float32 ulps of its own size), and
// the first of them (-1 if none).
inline int64_t merged_triangles(const Tessellation& T, const std::vector<float>& image,
                                int64_t& first) {
    int64_t count = 0;
    first = -1;
    const int64_t nt = T.num_triangles();
    for (int64_t t = 0; t < nt; ++t) {
        const int32_t* tri = &T.indices[size_t(3 * t)];
        for (int e = 0; e < 3; ++e) {
            const size_t a = size_t(tri[e]), b = size_t(tri[(e + 1) % 3]);
            const bool same32 = image[3 * a] == image[3 * b] &&
                                image[3 * a + 1] == image[3 * b + 1] &&
                                image[3 * a + 2] == image[3 * b + 2];
            const bool same64 = T.points[3 * a] == T.points[3 * b] &&
                                T.points[3 * a + 1] == T.points[3 * b + 1] &&
                                T.points[3 * a + 2] == T.points[3 * b + 2];
            if (same32 && !same64) {
                if (first < 0) first = t;
                ++count;
                break;
            }
        }
    }
    return count;
}

// std::max and std::min by value (the same result, a < b ? b : a): the reference versions
// sent the hot per-ray operands through the stack.
DISPBENCH_INLINE double vmax(double a, double b) { return a < b ? b : a; }
DISPBENCH_INLINE double vmin(double a, double b) { return b < a ? b : a; }
DISPBENCH_INLINE float vmin(float a, float b) { return b < a ? b : a; }
DISPBENCH_INLINE int vmax(int a, int b) { return a < b ? b : a; }
DISPBENCH_INLINE int vmin(int a, int b) { return b < a ? b : a; }

// The float32 next above float(x) for x >= 0 (FLT_MAX for x beyond it): nextafter's result,
// by the bit pattern (libm's call costs more than the rest of a ray's conversion).
DISPBENCH_INLINE float float_above(double x) {
    const double fmax = double(std::numeric_limits<float>::max());
    if (!(x < fmax)) return std::numeric_limits<float>::max();
    float f = float(x);
    uint32_t bits;
    std::memcpy(&bits, &f, 4);
    ++bits;  // x >= 0 finite: the next float up (0 -> the least subnormal)
    std::memcpy(&f, &bits, 4);
    return vmin(f, std::numeric_limits<float>::max());
}

// 2^-e for the power of two 2^e <= x < 2^(e+1) of a positive normal double x, and 2^e in
// `pow2`, from its exponent bits (no division; 0 when x is subnormal or 2^-e would not be a
// normal double).
DISPBENCH_INLINE double inv_pow2_below(double x, double& pow2) {
    uint64_t bits;
    std::memcpy(&bits, &x, 8);
    const int64_t E = int64_t((bits >> 52) & 0x7ff);  // biased exponent of x
    const int64_t R = 2046 - E;                        // biased exponent of 2^-e
    if (E == 0 || R <= 0 || R >= 2047) return 0.0;
    const uint64_t r = uint64_t(R) << 52, p = uint64_t(E) << 52;
    double out;
    std::memcpy(&out, &r, 8);
    std::memcpy(&pow2, &p, 8);
    return out;
}

// Embree's float32 ray in frame F for one double ray traced over [t_start, t_max]. Its
// direction is d scaled by a power of two kappa to |d|_inf in [1, 2) (exact: no division, no
// sqrt, and t = s + t_scale t_embree with t_scale = scale kappa a power of two, exact too).
// The start s is the later of t_start and the ray's entry into a sphere around the frame's
// box (centre, radius the padded half-diagonal over |d|_inf, which is at least the entry of the
// sphere of that radius), less a slack above the rounding of that entry; with back_off and
// s = t_start, s moves `margin` frame units (scaled by the origin's size in the frame) before
// t_start, so that a hit at exactly t_start is not lost to float32 rounding. tfar reaches the
// sphere's exit or t_max, whichever is first, plus `margin` of (span + origin) and the double
// rounding of the span, rounded up (a hit at exactly t_max is kept; the double check drops what
// lies beyond). A ray whose interval ends before the sphere or before t_start gets tfar = -1:
// Embree reports no hit without traversing. The moved origin o + s d is rounded once (fma) when
// o is far from the scene (where o + RN(s d) would lose the scene); near it, the plain
// expression is as precise as the scene's own coordinates. Returns kRayOk, or why the ray is
// refused: kRayDirection for a direction whose scale is out of double's normal range,
// kRayTooFar for a start so far along the ray (|s| |d|_inf > kMaxReach scale) that a double t
// there resolves less than 2^-18 of the scene's size, coarser than what pretess reports.
enum RayStatus { kRayOk = 0, kRayDirection = 1, kRayTooFar = 2 };
constexpr double kMaxReach = 0x1p34;

__attribute__((noinline)) inline int embree_ray_general(const EmbreeFrame& F, V3 o, V3 d, double t_start,
                       double t_max, double margin,
                       bool back_off, float o32[3], float d32[3], float& tfar, double& start,
                       double& t_scale) {
    const double dmax = vmax(std::fabs(d.x), vmax(std::fabs(d.y), std::fabs(d.z)));
    double inv_kappa;
    const double kappa = inv_pow2_below(dmax, inv_kappa);
    if (!(kappa > 0)) return kRayDirection;
    t_scale = F.scale * kappa;
    const V3 dk = kappa * d;  // exact
    d32[0] = float(dk.x), d32[1] = float(dk.y), d32[2] = float(dk.z);
    // Where a double t resolves less than 2^-18 of the scene's size (ulp(s) |d|).
    auto status = [&](double s) {
        return std::fabs(s) * dmax > kMaxReach * F.scale ? kRayTooFar : kRayOk;
    };
    const double oc0 = F.centre[0] - o.x, oc1 = F.centre[1] - o.y, oc2 = F.centre[2] - o.z;
    const double oc_inf = vmax(std::fabs(oc0), vmax(std::fabs(oc1), std::fabs(oc2)));
    double p[3];
    if (oc_inf <= F.close * F.scale && std::fabs(t_start) * dmax <= F.close * F.scale) {
        // Close to the scene (the common case: cameras, secondary rays): the start stays at
        // t_start (the float32 origin in the frame is within F.close frame units, rounded to
        // 2^-24 of that), tfar reaches t_max.
        double s = t_start;
        if (back_off) {
            const double reach = vmax(1.0, (oc_inf + std::fabs(t_start) * dmax) *
                                                   F.inv_scale);
            s = t_start - (margin * reach * t_scale + 0x1p-50 * std::fabs(t_start));
        }
        start = s;
        p[0] = (o.x + s * d.x - F.centre[0]) * F.inv_scale;
        p[1] = (o.y + s * d.y - F.centre[1]) * F.inv_scale;
        p[2] = (o.z + s * d.z - F.centre[2]) * F.inv_scale;
        o32[0] = float(p[0]), o32[1] = float(p[1]), o32[2] = float(p[2]);
        const double reach = vmax(vmax(std::fabs(p[0]), std::fabs(p[1])),
                                      vmax(std::fabs(p[2]), 1.0));
        const double inv_t_scale = F.inv_scale * inv_kappa;
        const double span = (t_max - s) * inv_t_scale;
        tfar = !(t_max >= s) ? -1.0f : float_above(span + margin * (span + reach));
        return status(s);
    }
    const double o_inf = vmax(std::fabs(o.x), vmax(std::fabs(o.y), std::fabs(o.z)));
    const double len2 = dk.x * dk.x + dk.y * dk.y + dk.z * dk.z;  // in [1, 12)
    const double dkmax = dmax * kappa;                          // in [1, 2)
    const double inv = 1.0 / (len2 * dkmax);
    // In units of tau = t / kappa (the parameter along dk).
    const double tc = (oc0 * dk.x + oc1 * dk.y + oc2 * dk.z) * (inv * dkmax);
    const double rt = F.radius * (inv * len2) + 0x1p-48 * (std::fabs(tc) + o_inf);
    const double t_in = (tc - rt) * kappa, t_out = (tc + rt) * kappa;
    const bool far = o_inf > F.near;
    auto frame_point = [&](double s) {
        if (far) {
            p[0] = (std::fma(s, d.x, o.x) - F.centre[0]) * F.inv_scale;
            p[1] = (std::fma(s, d.y, o.y) - F.centre[1]) * F.inv_scale;
            p[2] = (std::fma(s, d.z, o.z) - F.centre[2]) * F.inv_scale;
        } else {
            p[0] = (o.x + s * d.x - F.centre[0]) * F.inv_scale;
            p[1] = (o.y + s * d.y - F.centre[1]) * F.inv_scale;
            p[2] = (o.z + s * d.z - F.centre[2]) * F.inv_scale;
        }
        return vmax(vmax(std::fabs(p[0]), std::fabs(p[1])),
                        vmax(std::fabs(p[2]), 1.0));
    };
    double s = t_start;
    if (t_in > t_start) {
        s = t_in;
    } else if (back_off) {
        const double reach = frame_point(t_start);
        s = t_start - (margin * reach * t_scale + 0x1p-50 * std::fabs(t_start));
    }
    const double t_end = vmin(t_max, t_out);
    start = s;
    if (!(t_end >= t_start)) {
        o32[0] = o32[1] = o32[2] = 0.0f;
        tfar = -1.0f;
        return status(s);
    }
    const double reach = frame_point(s);
    o32[0] = float(p[0]), o32[1] = float(p[1]), o32[2] = float(p[2]);
    const double inv_t_scale = F.inv_scale * inv_kappa;
    const double span = (t_end - s) * inv_t_scale;
    const double round = 0x1p-50 * (std::fabs(t_end) + std::fabs(s)) * inv_t_scale;
    tfar = float_above(span + margin * (std::fabs(span) + reach) + round);
    return status(s);
}

// embree_ray for one double ray: the rays close to the scene (cameras, secondary rays: all
// of them in the harness's ray sets) inline, the same arithmetic as embree_ray_general's close
// branch in registers; the rest out of line (embree_ray_general). Answers are bitwise those of
// embree_ray_general (tests/test_pretess.py compares the two on every ray set).
DISPBENCH_INLINE int embree_ray(const EmbreeFrame& F, const double* o, const double* d,
                                    double t_start, double t_max, double margin, bool back_off,
                                    float* o32, float* d32, float& tfar, double& start,
                                    double& t_scale) {
    const double ox = o[0], oy = o[1], oz = o[2], dx = d[0], dy = d[1], dz = d[2];
    const double dmax = vmax(std::fabs(dx), vmax(std::fabs(dy), std::fabs(dz)));
    const double oc0 = F.centre[0] - ox, oc1 = F.centre[1] - oy, oc2 = F.centre[2] - oz;
    const double oc_inf = vmax(std::fabs(oc0), vmax(std::fabs(oc1), std::fabs(oc2)));
    const double close = F.close * F.scale;
    double inv_kappa;
    const double kappa = inv_pow2_below(dmax, inv_kappa);
    if (!(kappa > 0 && oc_inf <= close && std::fabs(t_start) * dmax <= close))
        return embree_ray_general(F, V3(ox, oy, oz), V3(dx, dy, dz), t_start, t_max, margin,
                                  back_off, o32, d32, tfar, start, t_scale);
    const double ts = F.scale * kappa;
    t_scale = ts;
    d32[0] = float(kappa * dx), d32[1] = float(kappa * dy), d32[2] = float(kappa * dz);
    double s = t_start;
    if (back_off) {
        const double reach = vmax(1.0, (oc_inf + std::fabs(t_start) * dmax) * F.inv_scale);
        s = t_start - (margin * reach * ts + 0x1p-50 * std::fabs(t_start));
    }
    start = s;
    const double p0 = (ox + s * dx - F.centre[0]) * F.inv_scale;
    const double p1 = (oy + s * dy - F.centre[1]) * F.inv_scale;
    const double p2 = (oz + s * dz - F.centre[2]) * F.inv_scale;
    o32[0] = float(p0), o32[1] = float(p1), o32[2] = float(p2);
    const double reach = vmax(vmax(std::fabs(p0), std::fabs(p1)), vmax(std::fabs(p2), 1.0));
    const double span = (t_max - s) * (F.inv_scale * inv_kappa);
    tfar = !(t_max >= s) ? -1.0f : float_above(span + margin * (span + reach));
    return std::fabs(s) * dmax > kMaxReach * F.scale ? kRayTooFar : kRayOk;
}

// Four lanes of the per-ray conversion and decode (GCC vector extensions: one AVX2 register
// in the AVX2 clones, two SSE2 registers in the baseline ones; the same IEEE operations).
typedef float DecF4 __attribute__((vector_size(16)));
typedef int32_t DecI4 __attribute__((vector_size(16)));
typedef uint32_t DecU4 __attribute__((vector_size(16)));
typedef double DecD4 __attribute__((vector_size(32)));
typedef int64_t DecL4 __attribute__((vector_size(32)));

DISPBENCH_INLINE DecD4 vabs4(DecD4 x) { return x < 0 ? -x : x; }
DISPBENCH_INLINE DecD4 vmax4(DecD4 a, DecD4 b) { return a < b ? b : a; }

// Four (x, y, z) triples from their lanes, interleaved: x0 y0 z0 x1 | y1 z1 x2 y2 | z2 x3 y3 z3
// (V: DecF4 with its mask DecI4, or DecD4 with DecL4; T the element).
template <class V, class M, class T>
DISPBENCH_INLINE void store_xyz4(V x, V y, V z, T* out) {
    const V xy = __builtin_shuffle(x, y, M{0, 4, 1, 5});   // x0 y0 x1 y1
    const V a = __builtin_shuffle(xy, z, M{0, 1, 4, 2});   // x0 y0 z0 x1
    const V yz = __builtin_shuffle(y, z, M{1, 5, 2, 6});   // y1 z1 y2 z2
    const V b = __builtin_shuffle(yz, x, M{0, 1, 6, 2});   // y1 z1 x2 y2
    const V zx = __builtin_shuffle(z, x, M{2, 7, 0, 0});   // z2 x3 . .
    const V zxy = __builtin_shuffle(zx, y, M{0, 1, 7, 0}); // z2 x3 y3 .
    const V c = __builtin_shuffle(zxy, z, M{0, 1, 2, 7});  // z2 x3 y3 z3
    std::memcpy(out, &a, sizeof a);
    std::memcpy(out + 4, &b, sizeof b);
    std::memcpy(out + 8, &c, sizeof c);
}

// embree_ray for rays i .. i + 4 when all four are close to the scene (embree_ray's inline
// case), lane by lane its operations in its order; false (nothing written) when one is not,
// or when one would be refused: the caller then converts the four one by one.
DISPBENCH_INLINE bool embree_ray4(const EmbreeFrame& F, const double* o, const double* d,
                                      const double* ts, const double* tm, double margin,
                                      bool back_off, float* o32, float* d32, float* tfar,
                                      double* start, double* t_scale) {
    const DecD4 ox{o[0], o[3], o[6], o[9]}, oy{o[1], o[4], o[7], o[10]},
        oz{o[2], o[5], o[8], o[11]};
    const DecD4 dx{d[0], d[3], d[6], d[9]}, dy{d[1], d[4], d[7], d[10]},
        dz{d[2], d[5], d[8], d[11]};
    const DecD4 t0{ts[0], ts[1], ts[2], ts[3]}, t1{tm[0], tm[1], tm[2], tm[3]};
    const DecD4 dmax = vmax4(vabs4(dx), vmax4(vabs4(dy), vabs4(dz)));
    const DecD4 oc_inf = vmax4(vabs4(F.centre[0] - ox),
                               vmax4(vabs4(F.centre[1] - oy), vabs4(F.centre[2] - oz)));
    // inv_pow2_below on the exponent bits.
    DecL4 bits;
    std::memcpy(&bits, &dmax, sizeof bits);
    const DecL4 E = (bits >> 52) & 0x7ff, R = 2046 - E;
    const DecL4 valid = (E != 0) & (R > 0) & (R < 2047);
    DecD4 kappa, inv_kappa;
    const DecL4 rb = R << 52, eb = E << 52;
    std::memcpy(&kappa, &rb, sizeof kappa);
    std::memcpy(&inv_kappa, &eb, sizeof inv_kappa);
    const double close = F.close * F.scale;
    const DecD4 ats = vabs4(t0);
    const DecL4 ok = valid & (kappa > 0) & (oc_inf <= close) & (ats * dmax <= close);
    if (!(ok[0] & ok[1] & ok[2] & ok[3])) return false;
    const DecD4 tsc = F.scale * kappa;
    DecD4 s = t0;
    if (back_off) {
        const DecD4 reach = vmax4(DecD4{} + 1.0, (oc_inf + ats * dmax) * F.inv_scale);
        s = t0 - (margin * reach * tsc + 0x1p-50 * ats);
    }
    if (vabs4(s)[0] * dmax[0] > kMaxReach * F.scale || vabs4(s)[1] * dmax[1] > kMaxReach * F.scale ||
        vabs4(s)[2] * dmax[2] > kMaxReach * F.scale || vabs4(s)[3] * dmax[3] > kMaxReach * F.scale)
        return false;
    const DecD4 p0 = (ox + s * dx - F.centre[0]) * F.inv_scale;
    const DecD4 p1 = (oy + s * dy - F.centre[1]) * F.inv_scale;
    const DecD4 p2 = (oz + s * dz - F.centre[2]) * F.inv_scale;
    const DecD4 reach = vmax4(vmax4(vabs4(p0), vabs4(p1)), vmax4(vabs4(p2), DecD4{} + 1.0));
    const DecD4 span = (t1 - s) * (F.inv_scale * inv_kappa);
    // float_above of x = span + margin (span + reach), lane by lane.
    const DecD4 x = span + margin * (span + reach);
    const double fmax = double(std::numeric_limits<float>::max());
    DecF4 f = __builtin_convertvector(x, DecF4);
    DecI4 fb;
    std::memcpy(&fb, &f, sizeof fb);
    fb += 1;
    std::memcpy(&f, &fb, sizeof f);
    const DecF4 fmaxv = DecF4{} + std::numeric_limits<float>::max();
    f = fmaxv < f ? fmaxv : f;
    const DecI4 below = __builtin_convertvector(x < fmax, DecI4);
    f = below ? f : fmaxv;
    const DecI4 reached = __builtin_convertvector(t1 >= s, DecI4);
    f = reached ? f : DecF4{} - 1.0f;
    const DecF4 fx = __builtin_convertvector(kappa * dx, DecF4),
                 fy = __builtin_convertvector(kappa * dy, DecF4),
                 fz = __builtin_convertvector(kappa * dz, DecF4);
    const DecF4 gx = __builtin_convertvector(p0, DecF4), gy = __builtin_convertvector(p1, DecF4),
                 gz = __builtin_convertvector(p2, DecF4);
    // Stored a vector at a time, the (x, y, z) triples interleaved as Embree's arrays hold them.
    std::memcpy(t_scale, &tsc, sizeof tsc);
    std::memcpy(start, &s, sizeof s);
    std::memcpy(tfar, &f, sizeof f);
    store_xyz4<DecF4, DecI4>(fx, fy, fz, d32);
    store_xyz4<DecF4, DecI4>(gx, gy, gz, o32);
    return true;
}

// embree_ray over rays b .. e (arrays as in Core::rays); the last refused ray's index and
// status go to bad and why. Compiled twice (AVX2 and baseline x86-64, the loader picks): the
// VEX encoding's three-operand forms and 16 more registers cut the conversion's instructions
// by a quarter; the same IEEE operations run in both (no FMA: AVX2 does not imply it, and
// -ffp-contract=off), so the same floats come out on every machine.
DISPBENCH_CLONES inline void embree_rays(const EmbreeFrame& frame, const double* o,
                                             const double* d, const double* ts,
                                             const double* tm, double margin, bool back_off,
                                             float* o32, float* d32, float* tfar, double* start,
                                             double* t_scale, int64_t b, int64_t e,
                                             int64_t& bad, int& why) {
    const EmbreeFrame F = frame;
    int64_t i = b;
    for (; i + 4 <= e; i += 4) {
        if (embree_ray4(F, o + 3 * i, d + 3 * i, ts + i, tm + i, margin, back_off, o32 + 3 * i,
                        d32 + 3 * i, tfar + i, start + i, t_scale + i))
            continue;
        for (int64_t l = i; l < i + 4; ++l) {
            const int st = embree_ray(F, o + 3 * l, d + 3 * l, ts[l], tm[l], margin, back_off,
                                      o32 + 3 * l, d32 + 3 * l, tfar[l], start[l], t_scale[l]);
            if (st != kRayOk) {
                why = st;
                bad = l;
            }
        }
    }
    for (; i < e; ++i) {
        const int st = embree_ray(F, o + 3 * i, d + 3 * i, ts[i], tm[i], margin, back_off,
                                  o32 + 3 * i, d32 + 3 * i, tfar[i], start[i], t_scale[i]);
        if (st != kRayOk) {
            why = st;
            bad = i;
        }
    }
}

// A hit in base-triangle terms (hit.hpp).
using MicroHit = SurfaceHit;

// The face and local index of micro-triangle id (face f owns face_offset[f] .. [f + 1]); with
// one level N for all faces (uniform_N > 0) a division, else a binary search.
inline int64_t face_of_micro(const int64_t* face_offset, int64_t num_faces, int uniform_N,
                             int64_t id) {
    // ids are below 2^31 (tessellate refuses more): a 32-bit division.
    if (uniform_N > 0)
        return int64_t(uint32_t(id) / (uint32_t(uniform_N) * uint32_t(uniform_N)));
    return int64_t(std::upper_bound(face_offset, face_offset + num_faces + 1, id) -
                   face_offset) - 1;
}

// The micro-triangle numbering of a mesh, for the decode: face_offset, the per-face levels and,
// with one level for all faces, N^2 (a 32-bit division per hit instead of a search).
struct MicroIndex {
    const int64_t* face_offset = nullptr;
    int64_t num_faces = 0;
    const int32_t* levels = nullptr;
    int uniform_N = 0;
    int64_t n2 = 0;
    double inv_N = 0, inv_n2 = 0;

    MicroIndex() = default;
    MicroIndex(const int64_t* fo, int64_t F, const int32_t* lv, int uN)
        : face_offset(fo), num_faces(F), levels(lv), uniform_N(uN), n2(int64_t(uN) * uN),
          inv_N(uN > 0 ? 1.0 / uN : 0.0), inv_n2(uN > 0 ? 1.0 / (double(uN) * uN) : 0.0) {}

    DISPBENCH_INLINE int64_t face(int64_t id) const {
        if (uniform_N > 0) {
            // id / N^2 by a multiplication (the division's latency was the decode's longest
            // step): ids are below 2^31, so the double product is within one of the quotient,
            // and one step each way makes it exact.
            int64_t f = int64_t(double(id) * inv_n2);
            f -= int64_t(f * n2 > id);
            f += int64_t((f + 1) * n2 <= id);
            return f;
        }
        return face_of_micro(face_offset, num_faces, 0, id);
    }
};

// Embree's hit (micro-triangle id, its u, v, Ng and t_embree, along the frame ray) in base
// terms, by arithmetic on the grid index alone (no displacement evaluation, nothing read but
// the numbering): the local index gives the cell's row i (an inverted row start, as in
// cell_of_local) and its place q in the row; the cell's corners' grid counts weighted by
// (1 - u - v, u, v) give the base barycentrics, in closed form: a lower cell (i, j, k) has
// corners (i+1, j, k), (i, j+1, k), (i, j, k+1), so b = (j + u) / N and c = (k + v) / N; an
// upper cell (i, j, k) has (i, j+1, k+1), (i+1, j, k+1), (i+1, j+1, k), so b = (j + 1 - u) / N
// and c = (k + 1 - v) / N. The unit normal is Ng's direction (as embreex returns it, along
// the winding's (v1 - v0) x (v2 - v0)); t = start + t_scale t_embree (t_scale from
// embree_ray, a power of two).
DISPBENCH_INLINE void decode_hit(const MicroIndex& mi, int64_t id, float u, float v, const float ng[3],
                       float t_embree, double start, double t_scale, MicroHit& h) {
    const int64_t f = mi.face(id);
    const int N = mi.levels[f];
    const int64_t L = id - mi.face_offset[f];
    // Row i: L in [i (2N - i), (i + 1) (2N - i - 1)); i = N - sqrt(N^2 - L), fixed by a step.
    // The double sqrt is within one row of the truth: one branch-free step each way (a
    // mispredicted loop branch per hit cost more than the rest of the decode).
    int i = int(float(N) - std::sqrt(float(int64_t(N) * N - L)));  // within a row: fixed
    i = vmax(0, vmin(N - 1, i));
    i -= int(i > 0 && row_start(N, i) > L);
    i += int(i + 1 < N && row_start(N, i + 1) <= L);
    const int q = int(L - row_start(N, i));
    const int j = q >> 1;
    const double invN = mi.uniform_N > 0 ? mi.inv_N : 1.0 / N;
    // Branch-free (a lower or an upper cell is a coin toss on random rays): the upper cell's
    // (j + 1 - u, k + 1 - v) with its k = N - 2 - i - j is (j + 1) + (-u), (N - 1 - i - j) + (-v),
    // the same doubles as the subtraction.
    const int odd = q & 1;
    const int k = N - 1 - i - j;
    const double su = odd ? -double(u) : double(u), sv = odd ? -double(v) : double(v);
    h.b = (double(j + odd) + su) * invN;
    h.c = (double(k) + sv) * invN;
    h.prim = int32_t(f);
    const V3 g{double(ng[0]), double(ng[1]), double(ng[2])};
    const double l2 = dot(g, g);
    // 1 / |Ng|: a float estimate and one Newton step in double (relative error about 1e-15,
    // without the double sqrt and division). Ng is float32, so |Ng|^2 is in float's range.
    const float r0 = 1.0f / std::sqrt(float(l2));
    const double r = double(r0) * (1.5 - 0.5 * l2 * double(r0) * double(r0));
    const bool unit = l2 > 0 && std::isfinite(r);
    h.normal = V3(unit ? r * g.x : 0.0, unit ? r * g.y : 0.0, unit ? r * g.z : 0.0);
    h.t = start + double(t_embree) * t_scale;
}

// decode_hit for four hits of one uniform level (mi.uniform_N > 0), lane by lane in vector
// registers (GCC vector extensions; the decode is a chain of dependent steps, so four chains
// side by side are what pays): every lane runs decode_hit's IEEE operations in its order (the
// quotient and the row in 32-bit integers, exact below 2^31; no FMA), so each lane's hit is
// decode_hit's bit for bit (tests/test_pretess.py).

// Four decoded hits, one lane each.
struct MicroHit4 {
    DecD4 t, b, c, nx, ny, nz;
    DecI4 face;
};

DISPBENCH_INLINE MicroHit4 decode_hit4(const MicroIndex& mi, const DecI4 id, const float* u,
                                       const float* v, const float* ng, const float* te,
                                       const double* start, const double* tsc) {
    const int N = mi.uniform_N;
    const DecU4 uid = DecU4(id), n2 = DecU4{} + uint32_t(mi.n2);
    // The face: id / N^2 by the double product, one step each way (MicroIndex::face).
    DecU4 f = DecU4(__builtin_convertvector(__builtin_convertvector(id, DecD4) * mi.inv_n2,
                                            DecI4));
    f += DecU4(f * n2 > uid);         // a true comparison is all ones: f - 1
    f -= DecU4((f + 1) * n2 <= uid);  // f + 1
    const DecI4 L = DecI4(uid - f * n2);
    // The row i and the place q in it (decode_hit's steps).
    const DecF4 x = __builtin_convertvector(DecI4(n2) - L, DecF4);
    const DecF4 root = DecF4(_mm_sqrt_ps(__m128(x)));
    DecI4 i = __builtin_convertvector((DecF4{} + float(N)) - root, DecI4);
    const DecI4 Nv = DecI4{} + N, last = Nv - 1;
    i = i < last ? i : last;
    i = 0 < i ? i : DecI4{};
    auto row_start4 = [&](DecI4 r) { return r * (2 * Nv - r); };
    i += DecI4((i > 0) & (row_start4(i) > L));
    i -= DecI4((i + 1 < Nv) & (row_start4(i + 1) <= L));
    const DecI4 q = L - row_start4(i), j = q >> 1, odd = q & 1, k = Nv - 1 - i - j;
    // Barycentrics: decode_hit's branch-free forms.
    DecF4 uf, vf, tf;
    std::memcpy(&uf, u, sizeof uf);
    std::memcpy(&vf, v, sizeof vf);
    std::memcpy(&tf, te, sizeof tf);
    const DecL4 oddm = __builtin_convertvector(odd, DecL4) != 0;
    const DecD4 ud = __builtin_convertvector(uf, DecD4), vd = __builtin_convertvector(vf, DecD4);
    const DecD4 su = oddm ? -ud : ud, sv = oddm ? -vd : vd;
    MicroHit4 h;
    h.b = (__builtin_convertvector(j + odd, DecD4) + su) * mi.inv_N;
    h.c = (__builtin_convertvector(k, DecD4) + sv) * mi.inv_N;
    // The unit normal: a float estimate of 1 / |Ng| and one Newton step in double.
    const DecD4 gx = DecD4{double(ng[0]), double(ng[3]), double(ng[6]), double(ng[9])};
    const DecD4 gy = DecD4{double(ng[1]), double(ng[4]), double(ng[7]), double(ng[10])};
    const DecD4 gz = DecD4{double(ng[2]), double(ng[5]), double(ng[8]), double(ng[11])};
    const DecD4 l2 = gx * gx + gy * gy + gz * gz;
    const DecF4 r0 = 1.0f / DecF4(_mm_sqrt_ps(__m128(__builtin_convertvector(l2, DecF4))));
    const DecD4 r0d = __builtin_convertvector(r0, DecD4);
    const DecD4 r = r0d * (1.5 - 0.5 * l2 * r0d * r0d);
    const DecD4 ar = r < 0 ? -r : r;
    const DecL4 unit = (l2 > 0) & (ar <= std::numeric_limits<double>::max());
    const DecD4 zero{};
    h.nx = unit ? r * gx : zero;
    h.ny = unit ? r * gy : zero;
    h.nz = unit ? r * gz : zero;
    DecD4 st, sc;
    std::memcpy(&st, start, sizeof st);
    std::memcpy(&sc, tsc, sizeof sc);
    h.t = st + __builtin_convertvector(tf, DecD4) * sc;
    h.face = DecI4(f);
    return h;
}

// The output rows of a trace pass (t, prim, bary, normal: the Hits arrays): a hit in base
// terms, or a miss (t = inf, prim = -1, bary and normal 0).
struct HitRows {
    double* t;
    int32_t* prim;
    double* bary;
    double* normal;

    DISPBENCH_INLINE void put(int64_t i, const MicroHit& h) const {
        t[i] = h.t;
        prim[i] = h.prim;
        bary[2 * i] = h.b;
        bary[2 * i + 1] = h.c;
        normal[3 * i] = h.normal.x;
        normal[3 * i + 1] = h.normal.y;
        normal[3 * i + 2] = h.normal.z;
    }
    DISPBENCH_INLINE void miss(int64_t i) const {
        t[i] = INFINITY;
        prim[i] = -1;
        bary[2 * i] = bary[2 * i + 1] = 0.0;
        normal[3 * i] = normal[3 * i + 1] = normal[3 * i + 2] = 0.0;
    }
};

// decode_hit over Embree's hits of rays begin .. begin + m (Embree's outputs m long, the
// rays' arrays n long; see Core::decode), kept only inside the closed [t0, t1] when `check`;
// a hit before t0 is flagged in `below` for the caller to retrace. Compiled twice (AVX2 and
// baseline x86-64) for the reason embree_rays is, the same IEEE operations in both.
DISPBENCH_CLONES inline void decode_hits(const MicroIndex& index, int64_t total,
                                             const int32_t* id, const float* pu,
                                             const float* pv, const float* pn, const float* pt,
                                             const double* ps, const double* pk,
                                             const double* t0, const double* t1, bool check,
                                             int64_t begin, int64_t m, double* ot, int32_t* op,
                                             double* ob, double* on, int32_t* om,
                                             uint8_t* obl) {
    const MicroIndex mi = index;
    const HitRows out{ot, op, ob, on};
    // Uniform N: four hits at a time (decode_hit4); misses decoded as micro-triangle 0, then
    // dropped below.
    int64_t k = 0;
    auto keep_hit = [&](int64_t i, int64_t k_, const MicroHit& h) {
        bool keep = true;
        obl[i] = 0;
        if (check) {
            if (h.t < t0[i]) obl[i] = 1;
            keep = h.t >= t0[i] && h.t <= t1[i];
        }
        om[i] = keep ? id[k_] : -1;
        if (keep)
            out.put(i, h);
        else
            out.miss(i);
    };
    auto drop = [&](int64_t i) {
        obl[i] = 0;
        om[i] = -1;
        out.miss(i);
    };
    if (mi.uniform_N > 0) {
        const DecD4 inf = DecD4{} + INFINITY, zero{};
        for (; k + 4 <= m; k += 4) {
            DecI4 ids;
            std::memcpy(&ids, id + k, sizeof ids);
            const DecI4 hit = (ids >= 0) & (ids < DecI4{} + int32_t(total));
            const MicroHit4 h = decode_hit4(mi, hit ? ids : DecI4{}, pu + k, pv + k,
                                            pn + 3 * k, pt + k, ps + k, pk + k);
            // keep_hit and drop for four lanes without a branch (on random rays a hit or a
            // miss is a coin toss, and its misprediction cost more than the decode), stored
            // a vector at a time.
            const int64_t i0 = begin + k;
            const DecL4 hitl = __builtin_convertvector(hit, DecL4);
            DecL4 keep = hitl, below = DecL4{};
            if (check) {
                DecD4 lo, hi;
                std::memcpy(&lo, t0 + i0, sizeof lo);
                std::memcpy(&hi, t1 + i0, sizeof hi);
                keep = hitl & (h.t >= lo) & (h.t <= hi);
                below = hitl & (h.t < lo);
            }
            const DecI4 keep4 = __builtin_convertvector(keep, DecI4);
            const DecD4 t = keep ? h.t : inf, b = keep ? h.b : zero, c = keep ? h.c : zero;
            const DecD4 nx = keep ? h.nx : zero, ny = keep ? h.ny : zero,
                        nz = keep ? h.nz : zero;
            const DecI4 face = keep4 ? h.face : DecI4{} - 1, micro = keep4 ? ids : DecI4{} - 1;
            std::memcpy(ot + i0, &t, sizeof t);
            std::memcpy(op + i0, &face, sizeof face);
            std::memcpy(om + i0, &micro, sizeof micro);
            const uint32_t bl = uint32_t(below[0] & 1) | uint32_t(below[1] & 1) << 8 |
                                uint32_t(below[2] & 1) << 16 | uint32_t(below[3] & 1) << 24;
            std::memcpy(obl + i0, &bl, sizeof bl);
            // (b, c) pairs and (x, y, z) triples interleaved, as the Hits arrays hold them.
            const DecD4 bc0 = __builtin_shuffle(b, c, DecL4{0, 4, 1, 5});
            const DecD4 bc1 = __builtin_shuffle(b, c, DecL4{2, 6, 3, 7});
            std::memcpy(ob + 2 * i0, &bc0, sizeof bc0);
            std::memcpy(ob + 2 * i0 + 4, &bc1, sizeof bc1);
            store_xyz4<DecD4, DecL4>(nx, ny, nz, on + 3 * i0);
        }
    }
    for (; k < m; ++k) {
        if (!(id[k] >= 0 && id[k] < total)) {
            drop(begin + k);
            continue;
        }
        MicroHit h;
        decode_hit(mi, id[k], pu[k], pv[k], pn + 3 * k, pt[k], ps[k], pk[k], h);
        keep_hit(begin + k, k, h);
    }
}

// The double hit of ray r on the plane of triangle S (the watertight test's sheared edge
// functions, without its inside check): t, and the corners' weights w (sum s) clamped into the
// triangle where rounding put the ray just outside it. False only for a triangle degenerate
// as seen along the ray (det == 0). Shared by pretess's refinement and the native methods'.
inline bool sheared_plane_hit(const Ray& r, const V3 S[3], double& t, double w[3], double& s) {
    const V3 a = S[0] - r.o, b = S[1] - r.o, c = S[2] - r.o;
    const double Ax = a[r.kx] - r.Sx * a[r.kz], Ay = a[r.ky] - r.Sy * a[r.kz];
    const double Bx = b[r.kx] - r.Sx * b[r.kz], By = b[r.ky] - r.Sy * b[r.kz];
    const double Cx = c[r.kx] - r.Sx * c[r.kz], Cy = c[r.ky] - r.Sy * c[r.kz];
    w[0] = Cx * By - Cy * Bx;
    w[1] = Ax * Cy - Ay * Cx;
    w[2] = Bx * Ay - By * Ax;
    const double det = w[0] + w[1] + w[2];
    if (det == 0) return false;
    const double T = w[0] * (r.Sz * a[r.kz]) + w[1] * (r.Sz * b[r.kz]) + w[2] * (r.Sz * c[r.kz]);
    t = T / det;
    s = 0;
    for (int q = 0; q < 3; ++q) s += (w[q] = std::max(0.0, w[q] / det));
    if (!(s > 0)) w[0] = w[1] = w[2] = s = 1.0;
    return true;
}

// The double-precision hit of a ray on the micro-triangle Embree named (id), from the stored
// double points (grid_point's S, so this is the very triangle `direct` tests, not its float32
// rounding; no displacement is evaluated), with the shear transform of the watertight test.
// Embree decides hit or miss on the float32 image; this gives t, barycentrics and normal to
// double precision. A ray that passed inside the float32 triangle but, by its rounding, just
// outside the double one gets the double plane's t and its weights clamped into the triangle.
// False only for a triangle that is degenerate as seen along the ray (det == 0).
inline bool refine_hit(const MeshView& m, const detail::Layout& L, const int64_t* face_offset,
                       int uniform_N, const double* points, const Ray& r, int64_t id,
                       MicroHit& out) {
    const int64_t f = face_of_micro(face_offset, m.num_faces, uniform_N, id);
    const int N = m.N[f];
    const CellCorners cc = cell_of_local(N, id - face_offset[f]);
    V3 S[3];
    for (int q = 0; q < 3; ++q)
        S[q] = load3(points + 3 * detail::vertex_id(m, L, f, N, cc.g[q][0], cc.g[q][1],
                                                    cc.g[q][2]));
    double w[3], s;
    if (!sheared_plane_hit(r, S, out.t, w, s)) return false;
    // The corners' base barycentrics, as grid_point computes them (count times 1/N).
    const double invN = 1.0 / N;
    double bb = 0, bc = 0;
    for (int q = 0; q < 3; ++q) {
        bb += w[q] * (cc.g[q][1] * invN);
        bc += w[q] * (cc.g[q][2] * invN);
    }
    out.prim = int32_t(f);
    out.b = bb / s;
    out.c = bc / s;
    out.normal = normalize(cross(S[1] - S[0], S[2] - S[0]));
    return true;
}

}  // namespace dispbench
