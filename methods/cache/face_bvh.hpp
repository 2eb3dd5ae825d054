// One base face tessellated at level N into caller-provided buffers, with a small BVH over its
// N^2 micro-triangles (the `cache` strategy's per-face geometry). The grid points come from
// grid_point (grid.hpp) and the cells from cell_of_local (grid.hpp), so this is the very
// micro-surface `direct` walks and `pretess` builds; everything stays double and the triangle
// test is ray.hpp's watertight one with direct's corner order, so a hit here is bitwise the
// hit direct finds on the same micro-triangle.
//
// Storage (all sized from N alone, so a cache slot can be preallocated):
//   points  (N+1)(N+2)/2 displaced grid points, row i holding j = 0 .. N - i   (24 B each)
//   cells   N^2 packed cells (i << 16 | j << 1 | upper), in BVH leaf order       (4 B each)
//   verts   3 N^2 slots: a leaf of triangles [first, first + count) lists its distinct
//           corners at [3 first, 3 first + nv) as offsets into points          (12 B per cell)
//   local   4 N^2 bytes: a cell's three corners as indices into its leaf's list; byte 3
//           of a leaf's first cell holds nv                                    (4 B per cell)
//   wide    face_wide_nodes(N^2) 4-wide nodes of 128 B: the median-split binary BVH (built
//           in a per-cache scratch of face_bvh_nodes(N^2) BvhNodes, float boxes rounded outward
//           like bvh.hpp) collapsed to 4 children per node, boxes stored axis by axis so that a
//           ray tests the 4 children in SSE2 lanes with the scalar test's exact operations
// The leaf lists let a ray shear each corner of a leaf once (about 9 corners for 8 cells)
// instead of three times per cell: intersect_sheared on the same sheared values is bitwise
// intersect_triangle (ray.hpp).
#pragma once
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <utility>
#include <vector>

#include "dispbench/bvh.hpp"
#include "dispbench/grid.hpp"
#include "dispbench/hit.hpp"
#include "dispbench/ray.hpp"
#include "dispbench/simd.hpp"
#include "dispbench/tessellate.hpp"

namespace dispbench {

// Leaves hold at most this many micro-triangles; splits halve the count, so leaves hold
// 4 .. 8 (or all of them, below 9) and there are fewer than N^2 / 2 nodes.
constexpr int kFaceLeaf = 8;

// Nodes the median-split build makes over n triangles (it depends on n alone).
inline int64_t face_bvh_nodes(int64_t n) {
    if (n <= kFaceLeaf) return 1;
    return 1 + face_bvh_nodes(n / 2) + face_bvh_nodes(n - n / 2);
}

namespace detail {
// 4-wide nodes collapse_wide makes from a binary node over n triangles.
inline int64_t wide_from(int64_t n) {
    int64_t kids[4], k = 0, total = 1;
    const int64_t halves[2] = {n / 2, n - n / 2};
    for (int64_t h : halves) {
        if (h > kFaceLeaf) kids[k++] = h / 2, kids[k++] = h - h / 2;
        else kids[k++] = h;
    }
    for (int64_t q = 0; q < k; ++q)
        if (kids[q] > kFaceLeaf) total += wide_from(kids[q]);
    return total;
}
}  // namespace detail

// 4-wide nodes of a face of n triangles (a single leaf, n <= kFaceLeaf, takes one node).
inline int64_t face_wide_nodes(int64_t n) { return n <= kFaceLeaf ? 1 : detail::wide_from(n); }

// Up to four children: child k is a leaf of triangles [first[k], first[k] + count[k]) when
// count[k] > 0, a node when count[k] == 0, absent when count[k] < 0.
struct alignas(16) WideNode {
    float lo[3][4], hi[3][4];
    int32_t first[4], count[4];
};

// A tessellated face: views into one cache slot.
struct FaceGeom {
    int32_t face = -1;
    int N = 0;
    double* points = nullptr;  // (face_points(N), 3)
    uint32_t* cells = nullptr;  // (N^2,)
    uint32_t* verts = nullptr;  // (3 N^2,)
    uint8_t* local = nullptr;   // (4 N^2,)
    BvhNode* nodes = nullptr;   // (face_bvh_nodes(N^2),) build scratch, shared by a cache
    WideNode* wide = nullptr;   // (face_wide_nodes(N^2),)
};

// Lanes of the cache's vector tests (GCC/Clang vector extensions): compiled to AVX2 in the
// AVX2 clone of trace_cache_ray (cache.hpp) and to SSE2 pairs in the baseline one; both run
// the same IEEE operations as the scalar code (no FMA: -ffp-contract=off), so the same doubles
// come out on every machine.
typedef double FaceV4 __attribute__((vector_size(32)));
typedef int64_t FaceM4 __attribute__((vector_size(32)));
typedef float FaceF4 __attribute__((vector_size(16)));
typedef int32_t FaceI4 __attribute__((vector_size(16)));
typedef double FaceV2 __attribute__((vector_size(16)));
typedef int64_t FaceM2 __attribute__((vector_size(16)));

// The per-ray constants of the face kernels, unpacked once per ray: V3's runtime index
// (a[r.kx]) costs a branch per use in the inner loops. Every value is the one Ray holds, and
// every formula below does the operations of shear_point and Bvh::slab in their order, so the
// results are bitwise theirs.
struct FaceRay {
    double o[3], inv[3];
    int kx, ky, kz;
    double Sx, Sy, Sz, tmin;
    explicit FaceRay(const Ray& r)
        : o{r.o.x, r.o.y, r.o.z}, inv{r.inv_d.x, r.inv_d.y, r.inv_d.z}, kx(r.kx), ky(r.ky),
          kz(r.kz), Sx(r.Sx), Sy(r.Sy), Sz(r.Sz), tmin(r.tmin) {}
    // shear_point(r, p): (p - o) then the shear, as ray.hpp orders them.
    Sheared shear(const double* p) const {
        const double ax = p[kx] - o[kx], ay = p[ky] - o[ky], az = p[kz] - o[kz];
        return {ax - Sx * az, ay - Sy * az, Sz * az};
    }
    // Bvh::slab (bvh.hpp) on a float box, unrolled; whether [tmin, tbest] meets the box, and
    // its entry t0.
    bool slab(const BvhNode& nd, double tbest, double& t0) const {
        double t1;
        return slab_test(nd, o, inv, tmin, tbest, t0, t1);
    }
};

// Build scratch: one micro-triangle's cell and centroid (float is enough to order them).
struct FaceBuildItem {
    uint32_t code;
    float c[3];
};

// A hit on one tessellated face (intersect_face leaves prim to its caller).
using FaceHit = SurfaceHit;

namespace detail {

// The box grown by 1e-9 of its magnitude and extent, then rounded outward to float. The float
// rounding alone is relative to each coordinate: a box face at 0 (a flat micro-triangle in a
// coordinate plane, as on a height-field sheet) kept no margin, and a ray through a shared
// edge there could be culled from both faces' boxes.
inline void set_face_box(BvhNode& nd, const double lo[3], const double hi[3]) {
    double mag = 0, ext = 0;
    for (int a = 0; a < 3; ++a)
        mag = std::max({mag, std::fabs(lo[a]), std::fabs(hi[a])}), ext = std::max(ext, hi[a] - lo[a]);
    const double pad = 1e-9 * (mag + ext);
    for (int a = 0; a < 3; ++a) {
        nd.lo[a] = std::nextafter(float(lo[a] - pad), -FLT_MAX);
        nd.hi[a] = std::nextafter(float(hi[a] + pad), FLT_MAX);
    }
}

// Median split on the longest centroid axis; node `node` covers items [begin, end). Boxes
// are made bottom-up in double (leaves from their corners, inner nodes as the union of their
// children), then rounded outward to float; lo/hi return the node's double box.
inline void face_split(FaceGeom& g, FaceBuildItem* items, int64_t begin, int64_t end,
                       int32_t node, int32_t& next, double lo_out[3], double hi_out[3],
                       bool presorted) {
    BvhNode& nd = g.nodes[node];
    const int64_t n = end - begin;
    if (n <= kFaceLeaf) {
        for (int a = 0; a < 3; ++a) lo_out[a] = INFINITY, hi_out[a] = -INFINITY;
        for (int64_t q = begin; q < end; ++q) {
            int cg[3][2];
            cell_corners(items[q].code, cg);
            for (int m = 0; m < 3; ++m) {
                const double* p = g.points + 3 * point_index(g.N, cg[m][0], cg[m][1]);
                for (int a = 0; a < 3; ++a)
                    lo_out[a] = std::min(lo_out[a], p[a]), hi_out[a] = std::max(hi_out[a], p[a]);
            }
        }
        set_face_box(nd, lo_out, hi_out);
        nd.first = int32_t(begin);
        nd.count = int32_t(n);
        return;
    }
    const int64_t mid = begin + n / 2;
    if (!presorted) {
        float lo[3] = {FLT_MAX, FLT_MAX, FLT_MAX}, hi[3] = {-FLT_MAX, -FLT_MAX, -FLT_MAX};
        for (int64_t q = begin; q < end; ++q)
            for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], items[q].c[a]),
                                        hi[a] = std::max(hi[a], items[q].c[a]);
        int axis = 0;
        for (int a = 1; a < 3; ++a)
            if (hi[a] - lo[a] > hi[axis] - lo[axis]) axis = a;
        // Ties broken by the cell code, so the build is deterministic whatever the library.
        std::nth_element(items + begin, items + mid, items + end,
                         [axis](const FaceBuildItem& x, const FaceBuildItem& y) {
                             return x.c[axis] < y.c[axis] ||
                                    (x.c[axis] == y.c[axis] && x.code < y.code);
                         });
    }
    const int32_t left = next;
    next += 2;
    nd.first = left;
    nd.count = 0;
    double lo2[3], hi2[3];
    face_split(g, items, begin, mid, left, next, lo_out, hi_out, presorted);
    face_split(g, items, mid, end, left + 1, next, lo2, hi2, presorted);
    for (int a = 0; a < 3; ++a)
        lo_out[a] = std::min(lo_out[a], lo2[a]), hi_out[a] = std::max(hi_out[a], hi2[a]);
    set_face_box(g.nodes[node], lo_out, hi_out);
}

}  // namespace detail

namespace detail {

struct ParamCell {
    double x, y;  // centroid on the equilateral parameter triangle
    uint32_t code;
};

// Median split of [begin, end) on the longer parameter axis, with the mid index that
// face_split uses, so that halving the resulting order reproduces this tree.
inline void param_split(ParamCell* c, int64_t begin, int64_t end) {
    const int64_t n = end - begin;
    if (n <= kFaceLeaf) return;
    double lo[2] = {INFINITY, INFINITY}, hi[2] = {-INFINITY, -INFINITY};
    for (int64_t q = begin; q < end; ++q) {
        lo[0] = std::min(lo[0], c[q].x), hi[0] = std::max(hi[0], c[q].x);
        lo[1] = std::min(lo[1], c[q].y), hi[1] = std::max(hi[1], c[q].y);
    }
    const bool ax = hi[1] - lo[1] > hi[0] - lo[0];
    const int64_t mid = begin + n / 2;
    std::nth_element(c + begin, c + mid, c + end, [ax](const ParamCell& a, const ParamCell& b) {
        const double ka = ax ? a.y : a.x, kb = ax ? b.y : b.x;
        return ka < kb || (ka == kb && a.code < b.code);
    });
    param_split(c, begin, mid);
    param_split(c, mid, end);
}

}  // namespace detail

namespace detail {

// Node `b` of the binary BVH as a 4-wide node: its children, each inner child replaced by its
// own two children. A root leaf becomes a node with one child.
inline int32_t collapse_wide(FaceGeom& g, int32_t b, int32_t& next) {
    const int32_t w = next++;
    int32_t kids[4];
    int k = 0;
    const BvhNode& root = g.nodes[b];
    if (root.count > 0) {
        kids[k++] = b;
    } else {
        for (int32_t c = root.first; c < root.first + 2; ++c) {
            if (g.nodes[c].count > 0) kids[k++] = c;
            else kids[k++] = g.nodes[c].first, kids[k++] = g.nodes[c].first + 1;
        }
    }
    for (int q = 0; q < 4; ++q) {
        WideNode& wn = g.wide[w];
        if (q >= k) {
            for (int a = 0; a < 3; ++a) wn.lo[a][q] = 0, wn.hi[a][q] = 0;
            wn.first[q] = 0, wn.count[q] = -1;
            continue;
        }
        const BvhNode& c = g.nodes[kids[q]];
        for (int a = 0; a < 3; ++a) wn.lo[a][q] = c.lo[a], wn.hi[a][q] = c.hi[a];
        if (c.count > 0) {
            wn.first[q] = c.first, wn.count[q] = c.count;
        } else {
            const int32_t child = collapse_wide(g, kids[q], next);
            g.wide[w].first[q] = child, g.wide[w].count[q] = 0;
        }
    }
    return w;
}

}  // namespace detail

// The cells of a level-N face ordered by a median-split kd-tree over their centroids in
// parameter space. The displaced surface is a smooth image of the parameter triangle, so
// halving this order (the same for every face of the level) gives a good BVH with no
// per-face sort. Computed once per level (allocates; never per face).
inline std::vector<uint32_t> param_order_cells(int N) {
    std::vector<detail::ParamCell> c;
    c.reserve(size_t(N) * N);
    const double h = std::sqrt(3.0) / 2;
    for (int i = 0; i < N; ++i)
        for (int j = 0; j < N - i; ++j)
            for (int up = 0; up < 2; ++up) {
                if (up && i + j > N - 2) continue;
                // Centroid (i + 1/3, j + 1/3) or (i + 2/3, j + 2/3) in grid units.
                const double gi = i + (up ? 2.0 : 1.0) / 3, gj = j + (up ? 2.0 : 1.0) / 3;
                c.push_back({gj + 0.5 * gi, h * gi, pack_cell(i, j, up != 0)});
            }
    detail::param_split(c.data(), 0, int64_t(c.size()));
    std::vector<uint32_t> out(c.size());
    for (size_t q = 0; q < c.size(); ++q) out[q] = c[q].code;
    return out;
}

// Tessellates face f at level g.N into g's buffers and builds its BVH; `scratch` holds N^2
// items. With `order` (param_order_cells(g.N)) the BVH halves that order; without, it splits at
// the median centroid of the longest axis (any level). Allocates nothing.
inline void build_face(const MeshView& m, const DispProgram& prog, int64_t f, FaceGeom& g,
                       FaceBuildItem* scratch, const uint32_t* order = nullptr) {
    const int N = g.N;
    g.face = int32_t(f);
    // The displaced grid points, from the shared evaluator.
    const FaceGrid fg(m, prog, f, N);
    for (int i = 0; i <= N; ++i)
        for (int j = 0; j <= N - i; ++j) {
            const GridPoint p = fg.point(i, j, N - i - j);
            double* o = g.points + 3 * point_index(N, i, j);
            o[0] = p.S.x, o[1] = p.S.y, o[2] = p.S.z;
        }
    const int64_t n2 = int64_t(N) * N;
    if (order) {
        for (int64_t l = 0; l < n2; ++l) scratch[l].code = order[l];
    } else {
        // The cells in tessellate.hpp's local order, with their centroids.
        for (int64_t l = 0; l < n2; ++l) {
            const CellCorners cc = cell_of_local(N, l);
            const bool upper = cc.g[0][0] == cc.g[1][0] - 1;  // upper: corner 1 has i + 1
            const int i = upper ? cc.g[0][0] : cc.g[1][0], j = upper ? cc.g[1][1] : cc.g[2][1];
            FaceBuildItem& it = scratch[l];
            it.code = pack_cell(i, j, upper);
            int cg[3][2];
            cell_corners(it.code, cg);
            V3 s(0, 0, 0);
            for (int q = 0; q < 3; ++q)
                s = s + load3(g.points + 3 * point_index(N, cg[q][0], cg[q][1]));
            it.c[0] = float(s.x / 3), it.c[1] = float(s.y / 3), it.c[2] = float(s.z / 3);
        }
    }
    int32_t next = 1;
    double lo[3], hi[3];
    detail::face_split(g, scratch, 0, n2, 0, next, lo, hi, order != nullptr);
    for (int64_t l = 0; l < n2; ++l) g.cells[l] = scratch[l].code;
    // Each leaf's distinct corners (a linear search over at most 3 kFaceLeaf of them).
    for (int32_t nd = 0; nd < next; ++nd) {
        const BvhNode& leaf = g.nodes[nd];
        if (leaf.count == 0) continue;
        uint32_t* vl = g.verts + 3 * int64_t(leaf.first);
        int nv = 0;
        for (int32_t q = 0; q < leaf.count; ++q) {
            int cg[3][2];
            cell_corners(g.cells[leaf.first + q], cg);
            uint8_t* loc = g.local + 4 * int64_t(leaf.first + q);
            for (int m = 0; m < 3; ++m) {
                const uint32_t off = uint32_t(3 * point_index(N, cg[m][0], cg[m][1]));
                int k = 0;
                while (k < nv && vl[k] != off) ++k;
                if (k == nv) vl[nv++] = off;
                loc[m] = uint8_t(k);
            }
            loc[3] = 0;
        }
        g.local[4 * int64_t(leaf.first) + 3] = uint8_t(nv);
    }
    int32_t next_wide = 0;
    detail::collapse_wide(g, 0, next_wide);
}

// intersect_sheared's (ray.hpp) first rejection: the edge functions U, V, W computed with its
// very operations, and true exactly when it returns false for their signs (some < 0 and some
// > 0), the comparisons combined without short-circuit branches.
DISPBENCH_INLINE bool edge_signs_differ(const Sheared& a, const Sheared& b, const Sheared& c) {
    const double U = c.x * b.y - c.y * b.x;
    const double V = a.x * c.y - a.y * c.x;
    const double W = b.x * a.y - b.y * a.x;
    return ((U < 0) | (V < 0) | (W < 0)) & ((U > 0) | (V > 0) | (W > 0));
}

namespace detail {

// FaceRay::slab on the four children of a wide node at once, in four double lanes (GCC/Clang
// vector extensions: one ymm register in the AVX2 clone of trace_cache_ray, two SSE2
// registers in the baseline one): the float boxes widened exactly, the same subtractions and
// products, and clip_slab's comparisons lane by lane (clip_slab_lanes), so a NaN crossing is ignored
// alike. Computing all three axes before the verdict changes nothing, since t0 only grows and
// t1 only shrinks. Returns the mask of children met; t0 gets their entry t, bitwise the
// scalar test's (tests/cpp/test_core.cpp).
DISPBENCH_INLINE int wide_slab(const WideNode& wn, const FaceRay& fr, double tbest, double t0[4]) {
    FaceV4 n = FaceV4{} + fr.tmin, f = FaceV4{} + tbest;
    for (int a = 0; a < 3; ++a) {
        FaceF4 lo, hi;
        std::memcpy(&lo, wn.lo[a], sizeof lo);
        std::memcpy(&hi, wn.hi[a], sizeof hi);
        const FaceV4 l = __builtin_convertvector(lo, FaceV4), h = __builtin_convertvector(hi, FaceV4);
        clip_slab_lanes<FaceV4>((l - fr.o[a]) * fr.inv[a], (h - fr.o[a]) * fr.inv[a], n, f);
    }
    std::memcpy(t0, &n, sizeof n);
    FaceI4 cnt;
    std::memcpy(&cnt, wn.count, sizeof cnt);
    // Met and present (count >= 0), as bits 1, 2, 4, 8.
    const FaceM4 met = (n <= f) & __builtin_convertvector(cnt >= 0, FaceM4) & FaceM4{1, 2, 4, 8};
    return int(met[0] | met[1] | met[2] | met[3]);
}

}  // namespace detail

// A child's data asked for as soon as it is pushed: a random ray's face data is rarely in the
// caches (the arena of a warm N = 64 cache is 57 MB on the icosphere), and the children pushed
// behind the near one are read only after its subtree, so their misses overlap its work.
// A node is its two cache lines; a leaf, its corner list and local indices (its points are
// known only once the list is read).
DISPBENCH_INLINE void prefetch_entry(const FaceGeom& g, int32_t first, int32_t count) {
    if (count == 0) {
        const char* p = reinterpret_cast<const char*>(g.wide + first);
        __builtin_prefetch(p);
        __builtin_prefetch(p + 64);
    } else {
        __builtin_prefetch(g.verts + 3 * int64_t(first));
        __builtin_prefetch(g.local + 4 * int64_t(first));
    }
}

// Nearest hit of r with t in [tmin, tbest) among the face's micro-triangles; lowers tbest.
// Returns the number of micro-triangles tested (a cost counter). `fr` is FaceRay(r). Children
// are visited nearest entry first; the order prunes, it does not change the nearest t.
DISPBENCH_INLINE int32_t intersect_face(const FaceGeom& g, const FaceRay& fr, double& tbest,
                                        FaceHit& hit, bool& found) {
    // Entries: a node (count 0) or a leaf, with the entry t of its box.
    struct Entry {
        double t0;
        int32_t first, count;
    };
    Entry stack[3 * 32 + 4];
    int sp = 0;
    int32_t tested = 0;
    stack[sp++] = {fr.tmin, 0, 0};
    const double invN = 1.0 / g.N;
    Sheared sv[3 * kFaceLeaf];
    while (sp > 0) {
        const Entry e = stack[--sp];
        if (e.t0 > tbest) continue;  // its box starts beyond the nearest hit so far
        if (e.count == 0) {
            const WideNode& wn = g.wide[e.first];
            double t0[4];
            int m = detail::wide_slab(wn, fr, tbest, t0);
            // Push far to near: up to 4 entries sorted by t0, descending.
            Entry kids[4];
            int k = 0;
            while (m) {
                const int q = __builtin_ctz(unsigned(m));
                m &= m - 1;
                Entry c{t0[q], wn.first[q], wn.count[q]};
                prefetch_entry(g, c.first, c.count);
                int p = k++;
                while (p > 0 && kids[p - 1].t0 < c.t0) kids[p] = kids[p - 1], --p;
                kids[p] = c;
            }
            for (int q = 0; q < k; ++q) stack[sp++] = kids[q];
            continue;
        }
        const uint32_t* vl = g.verts + 3 * int64_t(e.first);
        const uint8_t* loc = g.local + 4 * int64_t(e.first);
        const int nv = loc[3];
        for (int k = 0; k < nv; ++k) sv[k] = fr.shear(g.points + vl[k]);
        tested += e.count;
        // The leaf's candidates: the cells that intersect_sheared's first test (the edge
        // signs) does not reject, found without a branch per cell. That test is about one
        // mispredicted branch per cell when written with ||, as ray.hpp has it; its verdict
        // does not depend on tbest, so testing it for all cells first changes nothing.
        unsigned cand = 0;
        for (int32_t q = 0; q < e.count; ++q)
            cand |= unsigned(!edge_signs_differ(sv[loc[4 * q]], sv[loc[4 * q + 1]],
                                                sv[loc[4 * q + 2]])) << q;
        while (cand) {
            const int32_t q = __builtin_ctz(cand);
            cand &= cand - 1;
            const uint8_t* lq = loc + 4 * q;
            TriHit th;
            if (!intersect_sheared(sv[lq[0]], sv[lq[1]], sv[lq[2]], fr.tmin, tbest, th)) continue;
            tbest = th.t;
            found = true;
            hit.t = th.t;
            int cg[3][2];
            cell_corners(g.cells[e.first + q], cg);
            // Base barycentrics exactly as direct forms them from its corners' bary.
            const double wq[3] = {th.u, th.v, th.w};
            double bb = 0, bc = 0;
            for (int m = 0; m < 3; ++m) {
                bb += wq[m] * (cg[m][1] * invN);
                bc += wq[m] * ((g.N - cg[m][0] - cg[m][1]) * invN);
            }
            hit.b = bb;
            hit.c = bc;
            const V3 S0 = load3(g.points + vl[lq[0]]), S1 = load3(g.points + vl[lq[1]]),
                     S2 = load3(g.points + vl[lq[2]]);
            hit.normal = normalize(cross(S1 - S0, S2 - S0));
        }
    }
    return tested;
}

}  // namespace dispbench
