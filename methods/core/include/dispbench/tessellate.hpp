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
#include <limits>
#include <stdexcept>
#include <vector>

#include "dispbench/displacement.hpp"
#include "dispbench/grid.hpp"
#include "dispbench/mesh.hpp"
#include "dispbench/parallel.hpp"
#include "ray.hpp"

namespace dispbench {

struct Tessellation {
    std::vector<float> vertices;       // (num_vertices, 3)
    std::vector<int32_t> indices;      // (num_triangles, 3), wound like the base face
    std::vector<int64_t> face_offset;  // (F + 1,) first micro-triangle of each face
    int64_t num_vertices() const { return int64_t(vertices.size() / 3); }
    int64_t num_triangles() const { return int64_t(indices.size() / 3); }
};

// A cell of a level-N face as its three corners' grid counts, in the cell convention's order.
struct CellCorners {
    int g[3][3];
};

// Row i of a level-N face starts at local index i (2N - i).
inline int64_t row_start(int N, int i) { return int64_t(i) * (2 * int64_t(N) - i); }

// The cell holding local micro-triangle L (0 <= L < N^2) of a level-N face.
inline CellCorners cell_of_local(int N, int64_t L) {
    // Invert L = i (2N - i) + q: i = N - sqrt(N^2 - L), then fix rounding by one step.
    int i = int(double(N) - std::sqrt(double(N) * N - double(L)));
    i = std::max(0, std::min(N - 1, i));
    while (i > 0 && row_start(N, i) > L) --i;
    while (i + 1 < N && row_start(N, i + 1) <= L) ++i;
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

// The double-precision hit of a ray on the micro-triangle that Embree named (id): the cell's
// three corners are rebuilt with grid_point (so this is the very triangle `direct` tests, not
// its float32 rounding) and intersected with the shear transform of the watertight test. Embree
// decides hit or miss on the float32 surface; this gives t, barycentrics and normal to double
// precision. A ray that passed inside the float32 triangle but, by its rounding, just outside
// the double one gets the double plane's t and its weights clamped into the triangle.
// False only for a triangle that is degenerate as seen along the ray (det == 0).
struct MicroHit {
    double t;
    int32_t face;
    double b, c;
    V3 normal;
};

inline bool micro_hit(const MeshView& m, const DispProgram& prog, const int64_t* face_offset,
                      const Ray& r, int64_t id, MicroHit& out) {
    const int64_t F = m.num_faces;
    const int64_t f =
        int64_t(std::upper_bound(face_offset, face_offset + F + 1, id) - face_offset) - 1;
    const int N = m.N[f];
    const CellCorners cc = cell_of_local(N, id - face_offset[f]);
    const FaceGrid fg(m, prog, f, N);  // the face's constants once for its three corners
    GridPoint g[3];
    for (int q = 0; q < 3; ++q) g[q] = fg.point(cc.g[q][0], cc.g[q][1], cc.g[q][2]);
    // The watertight test's sheared edge functions, without its inside check.
    const V3 a = g[0].S - r.o, b = g[1].S - r.o, c = g[2].S - r.o;
    const double Ax = a[r.kx] - r.Sx * a[r.kz], Ay = a[r.ky] - r.Sy * a[r.kz];
    const double Bx = b[r.kx] - r.Sx * b[r.kz], By = b[r.ky] - r.Sy * b[r.kz];
    const double Cx = c[r.kx] - r.Sx * c[r.kz], Cy = c[r.ky] - r.Sy * c[r.kz];
    double w[3] = {Cx * By - Cy * Bx, Ax * Cy - Ay * Cx, Bx * Ay - By * Ax};
    const double det = w[0] + w[1] + w[2];
    if (det == 0) return false;
    const double T = w[0] * (r.Sz * a[r.kz]) + w[1] * (r.Sz * b[r.kz]) + w[2] * (r.Sz * c[r.kz]);
    out.t = T / det;
    // Weights of the corners; outside by rounding: clamp and renormalise.
    double s = 0;
    for (int q = 0; q < 3; ++q) s += (w[q] = std::max(0.0, w[q] / det));
    if (!(s > 0)) w[0] = w[1] = w[2] = s = 1.0;
    double bb = 0, bc = 0;
    for (int q = 0; q < 3; ++q) {
        bb += w[q] * g[q].bary[1];
        bc += w[q] * g[q].bary[2];
    }
    out.face = int32_t(f);
    out.b = bb / s;
    out.c = bc / s;
    out.normal = normalize(cross(g[1].S - g[0].S, g[2].S - g[0].S));
    return true;
}

// Embree's float32 ray for one double ray traced over [t_start, t_max]: the origin moved to
// o + s d, the direction, and tfar = t_max - s reaching past t_max by `margin` of
// (|t span| + |o + s d|_inf / |d|), then rounded up, so that a hit at exactly t_max is not lost
// to float32 rounding (the double check drops what lies beyond). With back_off, s also starts
// that margin before t_start (a hit at exactly t_start is kept likewise).
inline void embree_ray(V3 o, V3 d, double t_start, double t_max, double margin, bool back_off,
                       float o32[3], float d32[3], float& tfar, double& start) {
    const double inv_len = 1.0 / std::max(std::sqrt(dot(d, d)), 1e-300);
    auto reach = [&](double t) {
        const V3 p = o + t * d;
        return std::max({std::fabs(p.x), std::fabs(p.y), std::fabs(p.z)}) * inv_len;
    };
    double s = t_start;
    if (back_off) s -= margin * (std::fabs(t_start) + reach(t_start));
    start = s;
    const V3 p = o + s * d;
    o32[0] = float(p.x), o32[1] = float(p.y), o32[2] = float(p.z);
    // A unit direction: a float32 |d| of 1e-18 or 1e39 would under- or overflow; Embree's t
    // (and tfar) are then lengths, t = start + tfar_embree / |d|.
    d32[0] = float(d.x * inv_len), d32[1] = float(d.y * inv_len), d32[2] = float(d.z * inv_len);
    const double span = t_max - s;
    const double far = (span + margin * (std::fabs(span) + reach(s))) / inv_len;
    const double fmax = double(std::numeric_limits<float>::max());
    if (!(far < fmax)) {
        tfar = std::numeric_limits<float>::max();
        return;
    }
    tfar = std::nextafter(float(far), std::numeric_limits<float>::infinity());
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

// Builds the welded level-N micro-surface (levels per face in m.N) over `threads` threads.
inline Tessellation tessellate(const MeshView& m, const DispProgram& prog, int threads) {
    const int64_t F = m.num_faces;
    Tessellation T;
    T.face_offset.resize(size_t(F + 1));
    T.face_offset[0] = 0;
    for (int64_t f = 0; f < F; ++f) T.face_offset[size_t(f + 1)] =
        T.face_offset[size_t(f)] + int64_t(m.N[f]) * m.N[f];
    const int64_t nt = T.face_offset[size_t(F)];
    const detail::Layout L = detail::layout(m);
    if (L.num_vertices > std::numeric_limits<int32_t>::max() ||
        nt > std::numeric_limits<int32_t>::max())
        throw std::length_error("tessellate: more than 2^31 - 1 vertices or micro-triangles");
    // Unreferenced base vertices stay at the origin; Embree never reads them.
    T.vertices.assign(size_t(3 * L.num_vertices), 0.0f);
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
                    float* out = &T.vertices[size_t(3 * detail::vertex_id(m, L, f, N, i, j, k))];
                    out[0] = float(g.S.x);
                    out[1] = float(g.S.y);
                    out[2] = float(g.S.z);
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

}  // namespace dispbench
