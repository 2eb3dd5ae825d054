// One base face tessellated at level N into caller-provided buffers, with a small BVH over its
// N^2 micro-triangles (the `cache` strategy's per-face geometry). The grid points come from
// grid_point (grid.hpp) and the cells from cell_of_local (tessellate.hpp), so this is the very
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
//   nodes   face_bvh_nodes(N^2) nodes of 32 B (float boxes rounded outward, like bvh.hpp)
// The leaf lists let a ray shear each corner of a leaf once (about 9 corners for 8 cells)
// instead of three times per cell: intersect_sheared on the same sheared values is bitwise
// intersect_triangle (ray.hpp).
#pragma once
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "bvh.hpp"
#include "dispbench/grid.hpp"
#include "ray.hpp"
#include "tessellate.hpp"

namespace dispbench {

// Leaves hold at most this many micro-triangles; splits halve the count, so leaves hold
// 4 .. 8 (or all of them, below 9) and there are fewer than N^2 / 2 nodes.
constexpr int kFaceLeaf = 8;

// Nodes the median-split build makes over n triangles (it depends on n alone).
inline int64_t face_bvh_nodes(int64_t n) {
    if (n <= kFaceLeaf) return 1;
    return 1 + face_bvh_nodes(n / 2) + face_bvh_nodes(n - n / 2);
}

inline int64_t face_points(int N) { return int64_t(N + 1) * (N + 2) / 2; }

// Index of grid point (i, j) (k = N - i - j) in the points buffer.
inline int64_t point_index(int N, int i, int j) {
    return int64_t(i) * (N + 1) - int64_t(i) * (i - 1) / 2 + j;
}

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

// A tessellated face: views into one cache slot.
struct FaceGeom {
    int32_t face = -1;
    int N = 0;
    double* points = nullptr;  // (face_points(N), 3)
    uint32_t* cells = nullptr;  // (N^2,)
    uint32_t* verts = nullptr;  // (3 N^2,)
    uint8_t* local = nullptr;   // (4 N^2,)
    BvhNode* nodes = nullptr;   // (face_bvh_nodes(N^2),)
};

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
        double t1 = tbest;
        t0 = tmin;
        for (int a = 0; a < 3; ++a) {
            double ta = (double(nd.lo[a]) - o[a]) * inv[a], tb = (double(nd.hi[a]) - o[a]) * inv[a];
            if (ta > tb) std::swap(ta, tb);
            // NaN (0 * inf on a slab face) must not shrink the interval: test inside-out.
            if (ta > t0) t0 = ta;
            if (tb < t1) t1 = tb;
            if (!(t0 <= t1)) return false;
        }
        return true;
    }
};

// Build scratch: one micro-triangle's cell and centroid (float is enough to order them).
struct FaceBuildItem {
    uint32_t code;
    float c[3];
};

struct FaceHit {
    double t;
    double b, c;
    V3 normal;
};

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
}

// Nearest hit of r with t in [tmin, tbest) among the face's micro-triangles; lowers tbest.
// Returns the number of micro-triangles tested (a cost counter). `fr` is FaceRay(r).
inline int32_t intersect_face(const FaceGeom& g, const Ray& r, const FaceRay& fr,
                              double& tbest, FaceHit& hit, bool& found) {
    (void)r;
    int32_t stack[64];
    int sp = 0;
    int32_t tested = 0;
    double ta, tb;
    if (!fr.slab(g.nodes[0], tbest, ta)) return 0;
    stack[sp++] = 0;
    const double invN = 1.0 / g.N;
    Sheared sv[3 * kFaceLeaf];
    while (sp > 0) {
        const BvhNode& nd = g.nodes[stack[--sp]];
        if (nd.count == 0) {
            // Near child on top; the order prunes, it does not change the nearest t.
            const bool hl = fr.slab(g.nodes[nd.first], tbest, ta);
            const bool hr = fr.slab(g.nodes[nd.first + 1], tbest, tb);
            if (hl && hr) {
                const bool left_near = ta <= tb;
                stack[sp++] = nd.first + (left_near ? 1 : 0);
                stack[sp++] = nd.first + (left_near ? 0 : 1);
            } else if (hl) {
                stack[sp++] = nd.first;
            } else if (hr) {
                stack[sp++] = nd.first + 1;
            }
            continue;
        }
        const uint32_t* vl = g.verts + 3 * int64_t(nd.first);
        const uint8_t* loc = g.local + 4 * int64_t(nd.first);
        const int nv = loc[3];
        for (int k = 0; k < nv; ++k) sv[k] = fr.shear(g.points + vl[k]);
        for (int32_t q = 0; q < nd.count; ++q, loc += 4) {
            ++tested;
            TriHit th;
            if (!intersect_sheared(sv[loc[0]], sv[loc[1]], sv[loc[2]], fr.tmin, tbest, th))
                continue;
            tbest = th.t;
            found = true;
            hit.t = th.t;
            int cg[3][2];
            cell_corners(g.cells[nd.first + q], cg);
            // Base barycentrics exactly as direct forms them from its corners' bary.
            const double wq[3] = {th.u, th.v, th.w};
            double bb = 0, bc = 0;
            for (int m = 0; m < 3; ++m) {
                bb += wq[m] * (cg[m][1] * invN);
                bc += wq[m] * ((g.N - cg[m][0] - cg[m][1]) * invN);
            }
            hit.b = bb;
            hit.c = bc;
            const V3 S0 = load3(g.points + vl[loc[0]]), S1 = load3(g.points + vl[loc[1]]),
                     S2 = load3(g.points + vl[loc[2]]);
            hit.normal = normalize(cross(S1 - S0, S2 - S0));
        }
    }
    return tested;
}

}  // namespace dispbench
