// `hier`: the level-N micro-surface of `direct` (every point from grid_point, grid.hpp), traced
// through an implicit quadtree over each base triangle's barycentric grid.
//
// Tree. Face f at level N gets a virtual grid of side M = L 2^K >= N (K levels below the root,
// leaves L cells a side). The real grid is the corner of the virtual one at virtual corner 0:
// real point (i, j, k) is virtual (i + M - N, j, k). A node is a sub-triangle of the virtual
// grid, upright (points x >= a componentwise, side s) or inverted (points x <= c); its four
// children are the three corner sub-triangles and the inverted centre one. Nodes are stored in
// level order without pointers (children of node q at level l are 4q .. 4q + 3 at level l + 1);
// the root's box is per face (HierFace), also the face's box in the top-level BVH.
//
// Bounds (exact by construction). A leaf's box is the axis-aligned box of the displaced points
// S of its real grid points, as grid_point returns them: every micro-triangle of the leaf is
// the convex hull of three of them, so it lies in the box, whatever the normals' twist and
// including the points snapped to a coarser neighbour's edge (which are not convex
// combinations of the node's corners, so no prism-of-heights argument would cover them). A
// parent's box is the union of its children's. Leaf boxes are padded by 1e-9 of their
// magnitude and extent (far above the slab test's rounding). Stored boxes are 8-bit codes
// inside the parent's decoded box (6 bytes a node; the root's box is per face, in double):
// lower ends are encoded down and upper ends up, each checked in the very arithmetic the
// traversal decodes with (HierAxis), so the decoded box contains the padded exact one, and
// the ray's slab test runs in double on the decoded box. Leaf height ranges are 16-bit codes
// inside the face's range, encoded outward the same way. Virtual nodes with no real cell get
// an empty marker, which no ray enters.
//
// Traversal. Front to back over the top-level BVH of root boxes, then per face its root box and
// a fixed stack: a node's children are decoded and slab-tested, the ones entered are pushed
// far first, and a popped node whose entry t passed the best hit is dropped. A leaf of at most
// kHierScanLeaf cells a side is scanned cell by cell, a wider one descended on the fly (both
// cull cells by the leaf's height range before evaluating any height); a cell is tested with
// the watertight test of direct (intersect_triangle, ray.hpp) with corners in direct's order
// (so t, the barycentrics and the normal's orientation come out as direct's for the same
// cell). Since every micro-triangle lies in its leaf's box and every
// leaf's box in its ancestors', a nearer hit can only be pruned if its own box's entry is past
// the best t: the first hit is exact, not a heuristic.
#pragma once
#include <algorithm>
#include <atomic>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <cstring>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#include <stdexcept>
#include <vector>

#include "dispbench/adjacency.hpp"
#include "dispbench/bvh.hpp"
#include "dispbench/grid.hpp"
#include "dispbench/mesh.hpp"
#include "dispbench/parallel.hpp"

namespace dispbench {

// Largest leaf side the fixed per-ray row buffers hold.
constexpr int kHierMaxLeaf = 64;
// Leaves up to this side are scanned cell by cell; wider ones are descended on the fly.
constexpr int kHierScanLeaf = 4;

struct HierHit {
    double t;
    int32_t prim;
    double b, c;  // base barycentrics of the hit
    V3 normal;    // unit geometric normal of the micro-triangle
    int32_t cells = 0, nodes = 0, faces = 0;
    int32_t subs = 0;    // on-the-fly sub-triangle tests inside leaves
    int32_t leaves = 0;  // leaves entered
};

struct HierStats {
    int64_t overruns = 0;  // stack overflows (impossible by construction: depth <= 3K + 4)
};

// The boxes of four siblings (the children of one node), 8 bits a coordinate inside their
// parent's decoded box (HierAxis): 6 bytes a node instead of 24, so the default budget holds
// one level more. Lower ends are encoded down and upper ends up, each checked in the very
// arithmetic the traversal decodes with, so a decoded box always contains the node's exact
// (padded) box. Stored by axis, then child (lo[a][c]): one 4-byte load gives an axis of all
// four children to the vector test (children_slab). lo[0][c] > hi[0][c] marks a child with no
// real cell (a virtual one), which no ray enters.
struct HierQuad {
    uint8_t lo[3][4], hi[3][4];
};

// A leaf's grid heights, 16 bits each inside the face's range [HierFace::hlo, hhi] (8 would
// leave a deep leaf's range many times its true width), encoded outward as node boxes are:
// with the normals they bound where each of its (unsnapped) displaced points can be, which
// culls cells before any height is evaluated.
constexpr int kHierRangeSteps = 65535;
struct HierRange {
    uint16_t lo, hi;
};

struct HierFace {
    int64_t first = 0;  // index of this face's level-1 nodes in HierScene::nodes
    int64_t rfirst = 0; // index of this face's leaves in HierScene::ranges (K >= 1)
    double blo[3] = {0, 0, 0}, bhi[3] = {0, 0, 0};  // the root's box (padded, exact), the
                                                    // frame of the level-1 codes
    double hlo = 0, hhi = 0;  // the face's grid heights' range, the frame of the leaf codes
    int32_t K = 0;      // levels below the root
    int32_t L = 1;      // leaf side in cells
    int32_t M = 1;      // virtual grid side, L 2^K
};

// Number of stored nodes (levels 1 .. K) of a tree of depth K.
inline int64_t hier_node_count(int K) { return 4 * ((int64_t(1) << (2 * K)) - 1) / 3; }
// First index of level l (>= 1) inside a face's nodes.
inline int64_t hier_level_first(int l) { return hier_node_count(l - 1); }
// Bytes of a face's tree of depth K: node boxes and leaf ranges.
inline int64_t hier_node_bytes(int K) {
    return K == 0 ? 0
                  : hier_node_count(K) / 4 * int64_t(sizeof(HierQuad)) +
                        (int64_t(1) << (2 * K)) * int64_t(sizeof(HierRange));
}

// An interval [lo, hi] cut in n steps (255 for 8-bit codes): value(q) = min(lo + q step, hi),
// with step rounded up until value(n) is hi, so value(0) = lo and value(n) = hi exactly and
// value is monotone. Build and traversal use this one struct (no contraction,
// -ffp-contract=off), so they get the same doubles; it has no branch on the code.
struct HierAxis {
    double lo, hi, step;
    int n;
    HierAxis(double l, double h, int steps = 255)
        : lo(l), hi(h), step((h - l) * (1.0 / steps)), n(steps) {
        while (lo + double(n) * step < hi) step = next_up(step);
    }
    // std::nextafter(x, INFINITY) without the library call for x > 0 finite (step is): the
    // next double up is the next bit pattern.
    static double next_up(double x) {
        if (!(x > 0) || !std::isfinite(x)) return std::nextafter(x, INFINITY);
        uint64_t b;
        std::memcpy(&b, &x, 8);
        ++b;
        std::memcpy(&x, &b, 8);
        return x;
    }
    double at(int q) const { return std::min(lo + double(q) * step, hi); }
    // The largest code whose value is <= x (x in [lo, hi]).
    int down(double x) const {
        int q = step > 0 ? int(std::min(double(n), std::floor((x - lo) / step))) : 0;
        q = std::min(n, std::max(0, q));
        while (q > 0 && at(q) > x) --q;
        while (q < n && at(q + 1) <= x) ++q;
        return q;
    }
    // The smallest code whose value is >= x (x in [lo, hi]).
    int up(double x) const {
        int q = step > 0 ? int(std::min(double(n), std::ceil((x - lo) / step))) : n;
        q = std::min(n, std::max(0, q));
        while (q < n && at(q) < x) ++q;
        while (q > 0 && at(q - 1) >= x) --q;
        return q;
    }
};

namespace detail {

// A sub-triangle of the virtual grid: upright with base corner v (its points x >= v, x summing
// to M) or inverted with apex bound v (its points x <= v); side s.
struct HierTri {
    int v[3];
    int s;
    bool up;
};

inline HierTri hier_child(const HierTri& t, int c) {
    HierTri ch;
    const int h = t.s / 2;
    ch.s = h;
    if (c < 3) {
        // The corner child at corner c keeps the parent's orientation.
        ch.up = t.up;
        for (int q = 0; q < 3; ++q) ch.v[q] = t.v[q] + (q == c ? (t.up ? h : -h) : 0);
    } else {
        ch.up = !t.up;
        for (int q = 0; q < 3; ++q) ch.v[q] = t.v[q] + (t.up ? h : -h);
    }
    return ch;
}

struct LeafPoint {
    V3 S;
    double b, c;
    double x0, x1, y0, y1;  // box of the projected height segment (ray's shear frame)
    int g[3];               // real grid coordinates
    bool real, snapped, have;
};

// The face's corners in the ray's shear frame (ray.hpp): x, y of P - o and of n. A grid point's
// P and n are affine in its barycentrics, so theirs follow by interpolation; the rounding of
// that against grid_point's own is covered by `pad`.
struct FaceProj {
    double px[3], py[3], nx[3], ny[3];
    double pz[3], nz[3];  // t along the ray of P and the rate of t per unit h
    double ax, ay;        // unit axis across the face's mean projected normal (or zero)
    double pad, tpad;
};

// A corner of a sub-triangle in the ray's frame: FaceProj's quantities interpolated.
struct CornerProj {
    double px, py, nx, ny, pz, nz;
};

inline CornerProj midpoint(const CornerProj& a, const CornerProj& b) {
    return {0.5 * (a.px + b.px), 0.5 * (a.py + b.py), 0.5 * (a.nx + b.nx),
            0.5 * (a.ny + b.ny), 0.5 * (a.pz + b.pz), 0.5 * (a.nz + b.nz)};
}

inline FaceProj face_proj(const MeshView& m, int64_t f, const Ray& r, double hmax) {
    FaceProj fp;
    double mag = 0;
    const double o1 = std::fabs(r.o.x) + std::fabs(r.o.y) + std::fabs(r.o.z);
    for (int q = 0; q < 3; ++q) {
        const V3 P = m.p(m.corner(f, q)), n = m.n(m.corner(f, q)), a = P - r.o;
        fp.px[q] = a[r.kx] - r.Sx * a[r.kz];
        fp.py[q] = a[r.ky] - r.Sy * a[r.kz];
        fp.nx[q] = n[r.kx] - r.Sx * n[r.kz];
        fp.ny[q] = n[r.ky] - r.Sy * n[r.kz];
        fp.pz[q] = r.Sz * a[r.kz];
        fp.nz[q] = r.Sz * n[r.kz];
        const double p1 = std::fabs(P.x) + std::fabs(P.y) + std::fabs(P.z);
        const double n1 = std::fabs(n.x) + std::fabs(n.y) + std::fabs(n.z);
        mag = std::max(mag, p1 + o1 + hmax * n1);
    }
    // |Sx|, |Sy| <= 1: every term of the shear frame is within 3 mag; 1e-9 of it is far above
    // the rounding of both computations.
    fp.pad = 3e-9 * mag;
    fp.tpad = fp.pad * std::fabs(r.Sz);
    // Along the normals' projection the height segments are long; across it they nearly
    // vanish, which makes this axis the sharp one of the 2D test.
    const double mx = fp.nx[0] + fp.nx[1] + fp.nx[2], my = fp.ny[0] + fp.ny[1] + fp.ny[2];
    const double ml = std::sqrt(mx * mx + my * my);
    fp.ax = ml > 0 ? -my / ml : 0.0;
    fp.ay = ml > 0 ? mx / ml : 0.0;
    return fp;
}

// Visits the grid points of a sub-triangle of face f row by row (local v, then u) with their
// local coordinates; point(x0, x1, x2) is virtual, real iff x0 >= M - N.
template <class F>
void hier_rows(const HierTri& t, int M, F&& visit) {
    (void)M;
    const int sg = t.up ? 1 : -1;
    for (int v = 0; v <= t.s; ++v)
        for (int u = 0; u + v <= t.s; ++u) {
            const int x1 = t.v[1] + sg * u, x2 = t.v[2] + sg * v;
            visit(u, v, M - x1 - x2, x1, x2);
        }
}

inline GridPoint hier_grid_point(const FaceGrid& fg, int M, int x0, int x1, int x2) {
    return fg.point(x0 - (M - fg.N), x1, x2);
}

// Slots of a face's stored grid (hierstore): every point (i, j, k) by rows of k, and the 3N
// boundary points (some coordinate 0) apart: the k = 0 row, then j = 0, then i = 0.
inline int64_t hier_point_index(int N, int j, int k) {
    return int64_t(k) * (N + 1) - int64_t(k) * (k - 1) / 2 + j;
}
inline int64_t hier_edge_index(int N, int j, int k) {
    return k == 0 ? j : (j == 0 ? N + k : 2 * N + k);
}

// A face's grid as the leaves read it: its constants, and with stored heights (hierstore) the
// face's slice of them. Null h: every point is evaluated (hier).
struct LeafGrid {
    FaceGrid fg;
    const double* h;  // interior points' heights by hier_point_index
    const V3* edge;   // boundary points' displaced positions by hier_edge_index
};

// The point's displaced position, on first use. Stored heights give the same doubles as
// evaluation: an interior point's S is grid_point's own expression P + h n on the stored h
// (grid.hpp), and a boundary point (which may be snapped to a coarser edge) is stored whole.
inline void hier_eval(const LeafGrid& lg, LeafPoint& p) {
    if (p.have) return;
    if (lg.h) {
        const FaceGrid& fg = lg.fg;
        const int i = p.g[0], j = p.g[1], k = p.g[2];
        p.b = j * fg.invN;
        p.c = k * fg.invN;
        if (i != 0 && j != 0 && k != 0) {
            EvalPoint e;
            fg.interior(i, j, k, e);
            p.S = e.P + lg.h[hier_point_index(fg.N, j, k)] * e.n;
        } else {
            p.S = lg.edge[hier_edge_index(fg.N, j, k)];
        }
        p.have = true;
        return;
    }
    const GridPoint g = lg.fg.point(p.g[0], p.g[1], p.g[2]);
    p.S = g.S;
    p.b = g.bary[1];
    p.c = g.bary[2];
    p.have = true;
}

// The box grown by 1e-9 of its magnitude and extent: far above the rounding of the slab test
// and of the points themselves, far below a micro-triangle.
inline Box padded(const Box& b) {
    const V3 ext = b.hi - b.lo;
    const double mag = std::max({std::fabs(b.lo.x), std::fabs(b.lo.y), std::fabs(b.lo.z),
                                 std::fabs(b.hi.x), std::fabs(b.hi.y), std::fabs(b.hi.z)});
    const double pad = 1e-9 * (mag + std::max({ext.x, ext.y, ext.z}));
    Box p;
    p.lo = b.lo - V3(pad, pad, pad);
    p.hi = b.hi + V3(pad, pad, pad);
    return p;
}

// Displaced grid points of one leaf visit, direct-mapped by grid coordinates: the cells a ray
// reaches in a leaf share most of their corners.
struct PointCache {
    static constexpr int kSize = 32;
    int key[kSize][2];
    LeafPoint pt[kSize];
    PointCache() {
        for (auto& k : key) k[0] = -1;
    }
    const LeafPoint& get(const LeafGrid& lg, const int g[3]) {
        const int slot = (g[1] * 7 + g[2]) & (kSize - 1);
        LeafPoint& p = pt[slot];
        if (key[slot][0] != g[1] || key[slot][1] != g[2]) {
            key[slot][0] = g[1], key[slot][1] = g[2];
            for (int q = 0; q < 3; ++q) p.g[q] = g[q];
            p.have = false;
            hier_eval(lg, p);
        }
        return p;
    }
};

// A decoded box in double.
struct DBox {
    double lo[3], hi[3];
};

// A parent's decoded box as three axes, for decoding (and encoding) its four children.
struct DFrame {
    HierAxis ax[3];
    explicit DFrame(const DBox& p)
        : ax{{p.lo[0], p.hi[0]}, {p.lo[1], p.hi[1]}, {p.lo[2], p.hi[2]}} {}
    // Child c's decoded box; false for a virtual node.
    bool child(const HierQuad& qd, int c, DBox& b) const {
        if (qd.lo[0][c] > qd.hi[0][c]) return false;
        for (int a = 0; a < 3; ++a) b.lo[a] = ax[a].at(qd.lo[a][c]), b.hi[a] = ax[a].at(qd.hi[a][c]);
        return true;
    }
};

// Codes of the exact box b inside the parent's frame (b within it), rounded outward in
// HierAxis's arithmetic; an empty b (a virtual node) gets the marker.
inline void set_node_box(HierQuad& qd, int c, const DFrame& p, const Box& b) {
    if (!(b.lo.x <= b.hi.x)) {
        for (int a = 0; a < 3; ++a) qd.lo[a][c] = 255, qd.hi[a][c] = 0;
        return;
    }
    for (int a = 0; a < 3; ++a) {
        uint8_t& lo = qd.lo[a][c];
        uint8_t& hi = qd.hi[a][c];
        lo = uint8_t(p.ax[a].down(b.lo[a]));
        hi = uint8_t(p.ax[a].up(b.hi[a]));
        // Only a degenerate parent could invert them; then the whole parent range.
        if (lo > hi) lo = 0, hi = 255;
    }
}

// The per-ray walk (trace_hier_ray) is compiled twice (target_clones, AVX2 and baseline
// x86-64) with everything it calls forced inline, so that the vector tests below run in
// AVX2 registers inside one clone without a call per node.
#if defined(__GNUC__)
#define HIER_INLINE inline __attribute__((always_inline))
#define HIER_LAMBDA_INLINE __attribute__((always_inline))
#else
#define HIER_LAMBDA_INLINE
#define HIER_INLINE inline
#endif
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define HIER_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define HIER_CLONES
#endif

// Four doubles, one per sibling: GCC/Clang vector extensions. children_slab is inlined into
// both clones of trace_hier_ray: for AVX2 (one ymm register; the loader picks it where the
// CPU has it) and for baseline x86-64 (two SSE2 registers). Both run the same IEEE operations
// as the scalar code (no FMA: AVX2 does not imply it, and -ffp-contract=off), so the same
// doubles come out on every machine.
typedef double HierV4 __attribute__((vector_size(32)));
typedef int64_t HierM4 __attribute__((vector_size(32)));
typedef int32_t HierI4 __attribute__((vector_size(16)));
// Two doubles (x and y of one point): one SSE2 register.
typedef double HierV2 __attribute__((vector_size(16)));
typedef int64_t HierM2 __attribute__((vector_size(16)));

// Four 8-bit codes as doubles (exact). GCC widens bytes one by one from a vector
// conversion; two SSE2 unpacks do it in two instructions.
inline HierV4 codes4(const uint8_t* p) {
#if defined(__SSE2__)
    int32_t w;
    std::memcpy(&w, p, 4);
    const __m128i z = _mm_setzero_si128();
    const __m128i x = _mm_unpacklo_epi16(_mm_unpacklo_epi8(_mm_cvtsi32_si128(w), z), z);
    return __builtin_convertvector(HierI4(x), HierV4);
#else
    return HierV4{double(p[0]), double(p[1]), double(p[2]), double(p[3])};
#endif
}

// The four children of a node at once: each decoded exactly as DFrame::child does
// (HierAxis::at: the same operations, so the same doubles) and slab-tested exactly as
// box_slab does (the same comparisons, NaN ignored alike; computing all three axes before the
// verdict changes nothing, since t0 only grows and t1 only shrinks). Returns the mask of
// children entered; their boxes and entry t in cb, t0.
HIER_INLINE int children_slab(const DFrame& fr, const HierQuad& qd, const Ray& r, double tbest,
                         DBox cb[4], double t0[4]) {
    HierV4 vt0 = {r.tmin, r.tmin, r.tmin, r.tmin}, vt1 = {tbest, tbest, tbest, tbest};
    HierV4 vlo[3], vhi[3];
    for (int a = 0; a < 3; ++a) {
        const HierAxis& ax = fr.ax[a];
        const HierV4 ql = codes4(qd.lo[a]), qh = codes4(qd.hi[a]);
        const HierV4 lo = ax.lo + ql * ax.step, hi = ax.lo + qh * ax.step;
        const HierV4 top = {ax.hi, ax.hi, ax.hi, ax.hi};
        // std::min(v, hi) is (hi < v) ? hi : v.
        vlo[a] = top < lo ? top : lo;
        vhi[a] = top < hi ? top : hi;
        const double inv = r.inv_d[a], o = r.o[a];
        const HierV4 ta = (vlo[a] - o) * inv, tb = (vhi[a] - o) * inv;
        const HierM4 sw = ta > tb;
        const HierV4 tn = sw ? tb : ta, tf = sw ? ta : tb;
        vt0 = tn > vt0 ? tn : vt0;
        vt1 = tf < vt1 ? tf : vt1;
    }
    const HierM4 in = vt0 <= vt1;
    int mask = 0;
    for (int c = 0; c < 4; ++c) {
        if (!in[c] || qd.lo[0][c] > qd.hi[0][c]) continue;
        mask |= 1 << c;
        t0[c] = vt0[c];
        for (int a = 0; a < 3; ++a) cb[c].lo[a] = vlo[a][c], cb[c].hi[a] = vhi[a][c];
    }
    return mask;
}

HIER_INLINE bool box_slab(const DBox& bx, const Ray& r, double tbest, double& t0) {
    t0 = r.tmin;
    double t1 = tbest;
    for (int a = 0; a < 3; ++a) {
        const double inv = r.inv_d[a], o = r.o[a];
        double ta = (bx.lo[a] - o) * inv, tb = (bx.hi[a] - o) * inv;
        if (ta > tb) std::swap(ta, tb);
        // NaN (0 * inf on a slab face) must not shrink the interval: test inside-out.
        if (ta > t0) t0 = ta;
        if (tb < t1) t1 = tb;
        if (!(t0 <= t1)) return false;
    }
    return true;
}

}  // namespace detail

// Thrown by HierScene::build when its cancel flag is set (the bindings' Ctrl-C).
struct HierCancelled : std::runtime_error {
    HierCancelled() : std::runtime_error("hier: build cancelled") {}
};

struct HierScene {
    MeshView mesh;
    DispProgram prog;
    std::vector<HierFace> faces;
    std::vector<HierQuad> quads;  // per face from HierFace::first / 4: levels 1 .. K
    std::vector<HierRange> ranges;  // per leaf: its grid heights' [lo, hi]
    Bvh bvh;
    // hierstore: the level-N grid kept from the build (set before plan), so that leaves read
    // heights instead of evaluating them. Per face f from hoff[f] / eoff[f].
    bool store_heights = false;
    std::vector<double> heights;   // every grid point's h (hier_point_index; boundary unused)
    std::vector<V3> edge_points;   // boundary points' displaced S (hier_edge_index)
    std::vector<int64_t> hoff, eoff;

    // Depth per face: the smallest K with leaves of at most `leaf` cells a side, reduced while
    // the nodes would take more than max_bytes_per_tri per micro-triangle. False (and the face
    // in bad_face) when a face would need leaves wider than kHierMaxLeaf. Allocates the node,
    // range and (hierstore) height arrays: hier_plan_bytes gives their bytes beforehand. They
    // are filled in chunks between which `cancel` (may be null) is polled: zero-filling
    // gigabytes takes seconds; on cancel it throws HierCancelled.
    bool plan(int leaf, double max_bytes_per_tri, int64_t& bad_face,
              const std::atomic<bool>* cancel = nullptr) {
        if (!layout(leaf, max_bytes_per_tri, bad_face)) return false;
        cancel_ = cancel;
        fill(quads, size_t(node_total_ / 4), HierQuad{});
        fill(ranges, size_t(range_total_), HierRange{});
        if (store_heights) {
            hoff.assign(size_t(mesh.num_faces) + 1, 0);
            eoff.assign(size_t(mesh.num_faces) + 1, 0);
            for (int64_t f = 0; f < mesh.num_faces; ++f) {
                const int64_t N = mesh.N[f];
                hoff[size_t(f) + 1] = hoff[size_t(f)] + (N + 1) * (N + 2) / 2;
                eoff[size_t(f) + 1] = eoff[size_t(f)] + 3 * N;
            }
            fill(heights, size_t(hoff.back()), 0.0);
            fill(edge_points, size_t(eoff.back()), V3(0, 0, 0));
        }
        cancel_ = nullptr;
        return true;
    }

    // v = n copies of x, written 8 MiB at a time with the cancel flag polled in between (the
    // same vector as v.assign(n, x)).
    template <class T>
    void fill(std::vector<T>& v, size_t n, const T& x) {
        v.clear();
        v.reserve(n);
        const size_t chunk = std::max<size_t>(1, (size_t(8) << 20) / sizeof(T));
        while (v.size() < n) {
            if (cancelled()) throw HierCancelled();
            v.resize(std::min(n, v.size() + chunk), x);
        }
    }

    // The per-face layout of plan (depth, leaf side, offsets) and the node and range totals,
    // without allocating them.
    bool layout(int leaf, double max_bytes_per_tri, int64_t& bad_face) {
        faces.assign(size_t(mesh.num_faces), HierFace{});
        int64_t off = 0, roff = 0;
        for (int64_t f = 0; f < mesh.num_faces; ++f) {
            const int N = mesh.N[f];
            int K = 0;
            while ((int64_t(leaf) << K) < N) ++K;
            const double budget = max_bytes_per_tri * double(N) * double(N);
            while (K > 0 && double(hier_node_bytes(K)) > budget) --K;
            HierFace& hf = faces[size_t(f)];
            hf.K = K;
            // Leaf sides of the form 2^a or 3 2^a, so that leaves halve down to cells or to
            // three cells a side.
            int L = int((int64_t(N) + (int64_t(1) << K) - 1) >> K), nice = 1;
            while (nice < L && 3 * (nice / 2) < L) nice *= 2;
            hf.L = (nice >= L) ? nice : 3 * (nice / 2);
            hf.M = hf.L << K;
            hf.first = off;
            hf.rfirst = roff;
            off += hier_node_count(K);
            if (K > 0) roff += int64_t(1) << (2 * K);
            if (hf.L > kHierMaxLeaf) {
                bad_face = f;
                return false;
            }
        }
        node_total_ = off;
        range_total_ = roff;
        return true;
    }

    // layout's totals: stored nodes and leaf ranges of all faces.
    int64_t node_total() const { return node_total_; }
    int64_t range_total() const { return range_total_; }

    // Transient bytes of build_face for a tree of depth K: the leaves' height ranges, the
    // boxes of every level, and the decoded boxes and flags of two levels (the codes pass).
    static int64_t build_face_bytes(int K) {
        const int64_t leaves = int64_t(1) << (2 * K), upper = K > 0 ? leaves / 4 : 0;
        return leaves * 2 * int64_t(sizeof(double)) +
               (4 * leaves - 1) / 3 * int64_t(sizeof(Box)) +
               (leaves + upper) * int64_t(sizeof(detail::DBox) + 1);
    }

    // Leaf boxes from the level-N grid (faces in parallel), parents as unions, then the BVH.
    // `cancel` (may be null), polled between leaves, stops the build: it then throws
    // HierCancelled, leaving the scene unusable.
    void build(int threads, const std::atomic<bool>* cancel = nullptr) {
        cancel_ = cancel;
        std::vector<Box> roots(size_t(mesh.num_faces));
        fmax_.assign(size_t(mesh.num_faces), 0.0);
        parallel_for(mesh.num_faces, threads, [&](int64_t b, int64_t e, int) {
            for (int64_t f = b; f < e && !cancelled(); ++f) roots[size_t(f)] = build_face(f);
        }, 1);
        const bool stop = cancelled();
        cancel_ = nullptr;
        if (stop) throw HierCancelled();
        bvh.build(roots);
    }

    // Method.update (hier_kernel.hpp): the plan depends on the levels alone, so the n named
    // faces' trees (and stored heights) are rebuilt in their own slots, then the BVH over every
    // face's root box (kept exactly in HierFace::blo / bhi): bitwise build()'s on the new
    // program. mesh and prog must already be the new scene's.
    void rebuild(const int32_t* ids, int64_t n, int threads) {
        std::vector<Box> roots(faces.size());
        for (size_t f = 0; f < roots.size(); ++f) {
            roots[f].lo = V3(faces[f].blo[0], faces[f].blo[1], faces[f].blo[2]);
            roots[f].hi = V3(faces[f].bhi[0], faces[f].bhi[1], faces[f].bhi[2]);
        }
        parallel_for(n, threads, [&](int64_t b, int64_t e, int) {
            for (int64_t i = b; i < e; ++i) roots[size_t(ids[i])] = build_face(ids[i]);
        }, 1);
        bvh.build(roots);
    }

    size_t node_bytes() const {
        return quads.capacity() * sizeof(HierQuad) + ranges.capacity() * sizeof(HierRange);
    }
    // The stored grid alone (hierstore; zero for hier).
    size_t height_bytes() const {
        return heights.capacity() * sizeof(double) + edge_points.capacity() * sizeof(V3) +
               (hoff.capacity() + eoff.capacity()) * sizeof(int64_t);
    }
    size_t memory_bytes() const {
        return node_bytes() + height_bytes() + faces.capacity() * sizeof(HierFace) +
               fmax_.capacity() * sizeof(double) + bvh.memory_bytes();
    }

    detail::LeafGrid leaf_grid(int64_t f, int N) const {
        if (!store_heights) return {FaceGrid(mesh, prog, f, N), nullptr, nullptr};
        return {FaceGrid(mesh, prog, f, N), heights.data() + hoff[size_t(f)],
                edge_points.data() + eoff[size_t(f)]};
    }

    detail::HierTri root(int64_t f) const {
        const HierFace& hf = faces[size_t(f)];
        return {{0, 0, 0}, hf.M, true};
    }

    // Tests the real micro-triangles of leaf `leaf` (sub-triangle t) of face f that the ray can
    // hit; true if one gave a nearer hit. With the leaf's heights in [lo, hi], every displaced
    // point of a sub-triangle lies in the hull of its three corners' segments P + [lo, hi] n
    // (P and n are affine in the barycentrics), so a sub-triangle whose six segment ends,
    // projected along the ray, leave the ray outside their box holds no hit. The leaf is
    // descended by halves on the fly with that test (nothing stored, no height evaluated), and
    // only the cells reached are evaluated and intersected. A point snapped to a coarser
    // neighbour's edge is not on its segment: a leaf touching such an edge is scanned cell by
    // cell instead, with those cells always tested.
    bool test_leaf(int64_t f, const detail::HierTri& t, int64_t leaf, const detail::FaceProj& fp,
                   const Ray& r, HierHit& hit, double& tbest) const {
        const HierFace& hf = faces[size_t(f)];
        const int N = mesh.N[f], M = hf.M;
        double lo = hf.hlo, hi = hf.hhi;
        if (hf.K > 0) {
            const HierRange rg = ranges[size_t(hf.rfirst + leaf)];
            const HierAxis hax(hf.hlo, hf.hhi, kHierRangeSteps);
            lo = hax.at(rg.lo);
            hi = hax.at(rg.hi);
        }
        ++hit.leaves;
        if (touches_coarser_edge(f, t)) return scan_cells(f, t, lo, hi, fp, r, hit, tbest);
        struct Sub {
            detail::HierTri t;
            detail::CornerProj c[3];
            double tlb;  // lower bound of t over the sub-triangle's hull
        };
        Sub stack[3 * 8 + 4];
        int sp = 0;
        Sub& root = stack[sp++];
        root.t = t;
        for (int q = 0; q < 3; ++q) root.c[q] = corner_proj(t, q, N, M, fp);
        // The leaf's own 2D test: many leaves whose box the ray enters it misses.
        ++hit.subs;
        if (!ray_in_segments(root.c, lo, hi, fp, root.tlb) || root.tlb > tbest) return false;
        // A small leaf is cheaper scanned cell by cell than descended (the 2D test of a
        // sub-triangle costs several cells' culling tests).
        if (t.s <= kHierScanLeaf) return scan_cells(f, t, lo, hi, fp, r, hit, tbest);
        detail::PointCache cache;
        const detail::LeafGrid lg = leaf_grid(f, N);  // the face's constants once per leaf visit
        bool better = false;
        while (sp > 0) {
            if (stack[sp - 1].tlb > tbest) {
                --sp;
                continue;
            }
            const Sub u = stack[--sp];
            if (u.t.s == 1) {
                better |= test_unit(lg, u.t, M, cache, r, hit, tbest);
            } else if (u.t.s % 2 == 1) {
                better |= scan_cells(f, u.t, lo, hi, fp, r, hit, tbest);
            } else {
                // Children corners are the corners and the edge midpoints (P, n affine).
                detail::CornerProj mid[3];
                for (int q = 0; q < 3; ++q)
                    mid[q] = detail::midpoint(u.c[(q + 1) % 3], u.c[(q + 2) % 3]);
                // Children the ray can meet, nearest bound last on the stack.
                // Built in place on the stack, then ordered far to near.
                const int first = sp;
                for (int c = 0; c < 4; ++c) {
                    ++hit.subs;
                    Sub& x = stack[sp];
                    for (int q = 0; q < 3; ++q)
                        x.c[q] = c == 3 ? mid[q] : (q == c ? u.c[c] : mid[3 - c - q]);
                    if (!ray_in_segments(x.c, lo, hi, fp, x.tlb) || x.tlb > tbest) continue;
                    x.t = detail::hier_child(u.t, c);
                    int k = sp++;
                    while (k > first && stack[k - 1].tlb < stack[k].tlb) {
                        std::swap(stack[k - 1], stack[k]);
                        --k;
                    }
                }
            }
        }
        return better;
    }

    // Every cell of sub-triangle t, each culled by its own corners' projected segments.
    bool scan_cells(int64_t f, const detail::HierTri& t, double lo, double hi,
                    const detail::FaceProj& fp, const Ray& r, HierHit& hit,
                    double& tbest) const {
        // Row buffers sized for the leaf: the small ones are the common case.
        return t.s <= 8 ? scan_cells_n<8>(f, t, lo, hi, fp, r, hit, tbest)
                        : scan_cells_n<kHierMaxLeaf>(f, t, lo, hi, fp, r, hit, tbest);
    }

    template <int Cap>
    bool scan_cells_n(int64_t f, const detail::HierTri& t, double lo, double hi,
                      const detail::FaceProj& fp, const Ray& r, HierHit& hit,
                      double& tbest) const {
        const HierFace& hf = faces[size_t(f)];
        const int N = mesh.N[f], M = hf.M;
        const double invN = 1.0 / N;
        const int32_t* eN = mesh.edge_N ? mesh.edge_N + 3 * f : nullptr;
        const detail::LeafGrid lg = leaf_grid(f, N);  // the face's constants once per scan
        detail::LeafPoint rows[2][Cap + 1];
        const int sg = t.up ? 1 : -1;
        // Along a row (x2 fixed) a step in u moves x1 by sg and x0 by -sg, so the projected
        // P and n are affine in u: each row starts from the interpolation and steps by the
        // same increments (a few roundings of the face's magnitude, far below fp.pad).
        const detail::HierV2 dP = {sg * (fp.px[1] - fp.px[0]) * invN,
                                   sg * (fp.py[1] - fp.py[0]) * invN};
        const detail::HierV2 dn = {sg * (fp.nx[1] - fp.nx[0]) * invN,
                                   sg * (fp.ny[1] - fp.ny[0]) * invN};
        const detail::HierV2 vlo = {lo, lo}, vhi = {hi, hi}, vpad = {fp.pad, fp.pad};
        auto fill = [&](detail::LeafPoint* row, int v) {
            const int x2 = t.v[2] + sg * v;
            // The row's first point (u = 0), real or virtual (then extrapolated: still affine).
            const double w[3] = {(M - t.v[1] - x2 - (M - N)) * invN, t.v[1] * invN, x2 * invN};
            const detail::HierV2 P0 = {w[0] * fp.px[0] + w[1] * fp.px[1] + w[2] * fp.px[2],
                                       w[0] * fp.py[0] + w[1] * fp.py[1] + w[2] * fp.py[2]};
            const detail::HierV2 n0 = {w[0] * fp.nx[0] + w[1] * fp.nx[1] + w[2] * fp.nx[2],
                                       w[0] * fp.ny[0] + w[1] * fp.ny[1] + w[2] * fp.ny[2]};
            for (int u = 0; u + v <= t.s; ++u) {
                detail::LeafPoint& p = row[u];
                const int x1 = t.v[1] + sg * u, x0 = M - x1 - x2;
                p.real = x0 >= M - N;
                p.have = false;
                if (!p.real) continue;
                p.g[0] = x0 - (M - N), p.g[1] = x1, p.g[2] = x2;
                const int zeros = (p.g[0] == 0) + (p.g[1] == 0) + (p.g[2] == 0);
                p.snapped = false;
                if (zeros == 1 && eN) {
                    const int e = p.g[0] == 0 ? 0 : (p.g[1] == 0 ? 1 : 2);
                    p.snapped = eN[e] < N;
                }
                // (x, y) of P and n, and the box of P + [lo, hi] n, both axes at once.
                const double fu = double(u);
                const detail::HierV2 P = P0 + fu * dP, n = n0 + fu * dn;
                const detail::HierV2 a = vlo * n, b = vhi * n;
                const detail::HierV2 mn = b < a ? b : a, mx = a < b ? b : a;
                const detail::HierV2 bl = P + mn - vpad, bh = P + mx + vpad;
                p.x0 = bl[0], p.y0 = bl[1], p.x1 = bh[0], p.y1 = bh[1];
            }
        };
        bool better = false;
        fill(rows[0], 0);
        for (int v = 0; v < t.s; ++v) {
            detail::LeafPoint* p0 = rows[v & 1];
            detail::LeafPoint* p1 = rows[(v + 1) & 1];
            fill(p1, v + 1);
            for (int u = 0; u + v < t.s; ++u) {
                // Cell A: local (u, v), (u + 1, v), (u, v + 1); cell B: (u + 1, v),
                // (u + 1, v + 1), (u, v + 1). Upright, A is a lower cell of the face and B an
                // upper one; inverted, the other way round. This local order is direct's
                // corner order in all four cases.
                better |= test_cell(lg, p0[u], p0[u + 1], p1[u], r, hit, tbest);
                if (u + v + 1 < t.s)
                    better |= test_cell(lg, p1[u + 1], p1[u], p0[u + 1], r, hit, tbest);
            }
        }
        return better;
    }

    HIER_INLINE void trace_face(int64_t f, const Ray& r, HierHit& hit, double& tbest,
                                HierStats& st) const {
        const HierFace& hf = faces[size_t(f)];
        // The face's own box first: a top-level leaf may hold several faces.
        detail::DBox rootb;
        for (int a = 0; a < 3; ++a) rootb.lo[a] = hf.blo[a], rootb.hi[a] = hf.bhi[a];
        double troot;
        if (!detail::box_slab(rootb, r, tbest, troot)) return;
        ++hit.faces;
        // The ray's frame for the leaves' culling, computed when the first leaf is reached.
        detail::FaceProj fp;
        bool have_fp = false;
        auto leaf = [&](const detail::HierTri& t, int64_t q) {
            if (!have_fp) fp = detail::face_proj(mesh, f, r, face_hmax(f)), have_fp = true;
            test_leaf(f, t, q, fp, r, hit, tbest);
        };
        if (hf.K == 0) {
            leaf(root(f), 0);
            return;
        }
        // Small entries (the sub-triangle is rebuilt from q's digits at a leaf): the stack
        // moves are a large part of a node's cost.
        struct Entry {
            detail::DBox b;
            double t0;
            int64_t q;  // index within its level
            int level;
        };
        constexpr int kStack = 3 * 24 + 8;
        Entry stack[kStack];
        int sp = 0;
        stack[sp++] = {rootb, troot, 0, 0};
        const HierQuad* base = quads.data() + hf.first / 4;
        while (sp > 0) {
            --sp;
            if (stack[sp].t0 > tbest) continue;
            const int level = stack[sp].level;
            const int64_t q = stack[sp].q;
            if (level == hf.K) {
                leaf(leaf_tri(f, q), q);
                continue;
            }
            // Node q's children are 4q .. 4q + 3 of the next level: one quad.
            const int64_t quad = (hier_level_first(level + 1) + 4 * q) / 4;
            const detail::DFrame fr(stack[sp].b);
            // Children entered, decoded straight into the stack, then ordered nearest last.
            if (sp + 4 > kStack) {
                ++st.overruns;  // never by construction; counted, and the face is searched flat
                if (!have_fp) fp = detail::face_proj(mesh, f, r, face_hmax(f)), have_fp = true;
                test_leaf_flat(f, fp, r, hit, tbest);
                return;
            }
            double t0[4];
            detail::DBox cb[4];
            const int entered = detail::children_slab(fr, base[quad], r, tbest, cb, t0);
            hit.nodes += 4;
            // Entered children ordered far to near (the near one is popped next; equal entries
            // keep child order), by index, so each entry is written once.
            int ord[4], n = 0;
            for (int c = 0; c < 4; ++c) {
                if (!(entered & (1 << c))) continue;
                int k = n++;
                for (; k > 0 && t0[ord[k - 1]] < t0[c]; --k) ord[k] = ord[k - 1];
                ord[k] = c;
            }
            for (int k = 0; k < n; ++k) {
                const int c = ord[k];
                Entry& x = stack[sp++];
                x.b = cb[c];
                x.t0 = t0[c];
                x.q = 4 * q + c;
                x.level = level + 1;
            }
        }
    }

    // The sub-triangle of leaf q (level K): q's base-4 digits from the root down.
    detail::HierTri leaf_tri(int64_t f, int64_t q) const {
        const int K = faces[size_t(f)].K;
        detail::HierTri t = root(f);
        for (int l = K - 1; l >= 0; --l) t = detail::hier_child(t, int((q >> (2 * l)) & 3));
        return t;
    }

private:
    bool test_cell(const detail::LeafGrid& lg, detail::LeafPoint& a, detail::LeafPoint& b,
                   detail::LeafPoint& c, const Ray& r, HierHit& hit, double& tbest) const {
        if (!(a.real && b.real && c.real)) return false;
        if (!(a.snapped || b.snapped || c.snapped)) {
            // The ray is the origin of the shear frame.
            if (std::min({a.x0, b.x0, c.x0}) > 0 || std::max({a.x1, b.x1, c.x1}) < 0 ||
                std::min({a.y0, b.y0, c.y0}) > 0 || std::max({a.y1, b.y1, c.y1}) < 0)
                return false;
        }
        detail::hier_eval(lg, a);
        detail::hier_eval(lg, b);
        detail::hier_eval(lg, c);
        ++hit.cells;
        return hit_cell(lg.fg.f, a, b, c, r, hit, tbest);
    }

    static bool hit_cell(int64_t f, const detail::LeafPoint& a, const detail::LeafPoint& b,
                         const detail::LeafPoint& c, const Ray& r, HierHit& hit, double& tbest) {
        TriHit th;
        if (!intersect_triangle(r, a.S, b.S, c.S, r.tmin, tbest, th)) return false;
        tbest = th.t;
        hit.t = th.t;
        hit.prim = int32_t(f);
        hit.b = th.u * a.b + th.v * b.b + th.w * c.b;
        hit.c = th.u * a.c + th.v * b.c + th.w * c.c;
        hit.normal = normalize(cross(b.S - a.S, c.S - a.S));
        return true;
    }

    // Whether sub-triangle t holds a real point of an edge towards a coarser neighbour.
    bool touches_coarser_edge(int64_t f, const detail::HierTri& t) const {
        if (!mesh.edge_N) return false;
        const int N = mesh.N[f], M = faces[size_t(f)].M;
        for (int q = 0; q < 3; ++q) {
            if (mesh.edge_N[3 * f + q] >= N) continue;
            const int lowest = t.up ? t.v[q] : t.v[q] - t.s, edge = q == 0 ? M - N : 0;
            if (lowest <= edge) return true;
        }
        return false;
    }

    // The 2D test of test_leaf: can the ray meet the hull of t's corner segments?
    // Corner q of sub-triangle t in the ray's frame. Virtual corners (outside the face)
    // extrapolate P and n: still affine.
    static detail::CornerProj corner_proj(const detail::HierTri& t, int q, int N, int M,
                                          const detail::FaceProj& fp) {
        int g[3] = {t.v[0], t.v[1], t.v[2]};
        g[q] += t.up ? t.s : -t.s;
        const double invN = 1.0 / N;
        const double w[3] = {(g[0] - (M - N)) * invN, g[1] * invN, g[2] * invN};
        auto mix = [&](const double* a) { return w[0] * a[0] + w[1] * a[1] + w[2] * a[2]; };
        return {mix(fp.px), mix(fp.py), mix(fp.nx), mix(fp.ny), mix(fp.pz), mix(fp.nz)};
    }

    // The 2D test of test_leaf on three corners; tlb: a lower bound of t over their hull (t
    // is affine along the ray's axis kz).
    static bool ray_in_segments(const detail::CornerProj c[3], double lo, double hi,
                                const detail::FaceProj& fp, double& tlb) {
        double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
        double a0 = INFINITY, a1 = -INFINITY, z0 = INFINITY;
        for (int q = 0; q < 3; ++q) {
            const detail::CornerProj& k = c[q];
            x0 = std::min(x0, k.px + std::min(lo * k.nx, hi * k.nx));
            x1 = std::max(x1, k.px + std::max(lo * k.nx, hi * k.nx));
            y0 = std::min(y0, k.py + std::min(lo * k.ny, hi * k.ny));
            y1 = std::max(y1, k.py + std::max(lo * k.ny, hi * k.ny));
            const double ap = fp.ax * k.px + fp.ay * k.py, an = fp.ax * k.nx + fp.ay * k.ny;
            a0 = std::min(a0, ap + std::min(lo * an, hi * an));
            a1 = std::max(a1, ap + std::max(lo * an, hi * an));
            z0 = std::min(z0, k.pz + std::min(lo * k.nz, hi * k.nz));
        }
        // Extrapolated corners reach about twice the face's magnitude: four times the pad.
        const double pad = 4 * fp.pad;
        tlb = z0 - 4 * fp.tpad;
        return x0 - pad <= 0 && x1 + pad >= 0 && y0 - pad <= 0 && y1 + pad >= 0 &&
               a0 - 2 * pad <= 0 && a1 + 2 * pad >= 0;
    }

    // The one cell of a side-1 sub-triangle: corner q is v +- e_q, direct's corner order for
    // a lower (upright) and an upper (inverted) cell alike.
    bool test_unit(const detail::LeafGrid& lg, const detail::HierTri& t, int M,
                   detail::PointCache& cache, const Ray& r, HierHit& hit, double& tbest) const {
        const int N = lg.fg.N;
        const detail::LeafPoint* p[3];
        for (int q = 0; q < 3; ++q) {
            int g[3] = {t.v[0], t.v[1], t.v[2]};
            g[q] += t.up ? 1 : -1;
            if (g[0] < M - N) return false;  // a virtual cell
            g[0] -= M - N;
            p[q] = &cache.get(lg, g);
        }
        ++hit.cells;
        return hit_cell(lg.fg.f, *p[0], *p[1], *p[2], r, hit, tbest);
    }

    // The whole face leaf by leaf (the stack-overflow fallback; unreachable by construction).
    void test_leaf_flat(int64_t f, const detail::FaceProj& fp, const Ray& r, HierHit& hit,
                        double& tbest) const {
        const HierFace& hf = faces[size_t(f)];
        for_each_leaf(root(f), hf.K, 0, [&](const detail::HierTri& t, int64_t q) {
            test_leaf(f, t, q, fp, r, hit, tbest);
        });
    }

    // Largest |h| of the face's leaves (sizes the projection's rounding pad).
    double face_hmax(int64_t f) const { return fmax_[size_t(f)]; }
    std::vector<double> fmax_;
    int64_t node_total_ = 0, range_total_ = 0;  // layout's totals: nodes and leaf ranges
    const std::atomic<bool>* cancel_ = nullptr;  // set during build
    bool cancelled() const { return cancel_ && cancel_->load(std::memory_order_relaxed); }

    template <class F>
    static void for_each_leaf(const detail::HierTri& t, int depth, int64_t q, F&& visit) {
        if (depth == 0) {
            visit(t, q);
            return;
        }
        for (int c = 0; c < 4; ++c) for_each_leaf(detail::hier_child(t, c), depth - 1, 4 * q + c, visit);
    }

    // Returns the root's box: the union of the padded leaf boxes.
    Box build_face(int64_t f) {
        HierFace& hf = faces[size_t(f)];
        const int N = mesh.N[f], M = hf.M;
        std::vector<double> hlo(size_t(1) << (2 * hf.K)), hhi(hlo.size());
        const FaceGrid fg(mesh, prog, f, N);
        double* H = store_heights ? heights.data() + hoff[size_t(f)] : nullptr;
        V3* E = store_heights ? edge_points.data() + eoff[size_t(f)] : nullptr;
        auto leaf_box = [&](const detail::HierTri& t, int64_t q) {
            Box b;
            if (cancelled()) return b;  // the build stops: skip the rest cheaply
            double lo = INFINITY, hi = -INFINITY;
            detail::hier_rows(t, M, [&](int, int, int x0, int x1, int x2) {
                if (x0 < M - N) return;
                const GridPoint g = detail::hier_grid_point(fg, M, x0, x1, x2);
                if (H) {
                    if (x0 - (M - N) != 0 && x1 != 0 && x2 != 0)
                        H[detail::hier_point_index(N, x1, x2)] = g.h;
                    else
                        E[detail::hier_edge_index(N, x1, x2)] = g.S;
                }
                b.grow(g.S);
                lo = std::min(lo, g.h), hi = std::max(hi, g.h);
            });
            hlo[size_t(q)] = lo, hhi[size_t(q)] = hi;
            return b.lo.x <= b.hi.x ? detail::padded(b) : b;
        };
        // Leaf boxes and height ranges (exact, in double), then level by level up as unions.
        std::vector<std::vector<Box>> levels(size_t(hf.K) + 1);
        levels[size_t(hf.K)].resize(hlo.size());
        for_each_leaf(root(f), hf.K, 0, [&](const detail::HierTri& t, int64_t q) {
            levels[size_t(hf.K)][size_t(q)] = leaf_box(t, q);
        });
        if (cancelled()) return Box{};
        hf.hlo = *std::min_element(hlo.begin(), hlo.end());
        hf.hhi = *std::max_element(hhi.begin(), hhi.end());
        fmax_[size_t(f)] = std::max(std::fabs(hf.hlo), std::fabs(hf.hhi));
        for (int l = hf.K; l >= 1; --l) {
            std::vector<Box>& up = levels[size_t(l) - 1];
            up.assign(levels[size_t(l)].size() / 4, Box{});
            for (size_t q = 0; q < levels[size_t(l)].size(); ++q) up[q / 4].grow(levels[size_t(l)][q]);
        }
        const Box rootb = levels[0][0];
        for (int a = 0; a < 3; ++a) hf.blo[a] = rootb.lo[a], hf.bhi[a] = rootb.hi[a];
        if (hf.K == 0) return rootb;
        // Leaf ranges inside the face's range.
        HierRange* rg = ranges.data() + hf.rfirst;
        const HierAxis hax(hf.hlo, hf.hhi, kHierRangeSteps);
        for (size_t q = 0; q < hlo.size(); ++q) {
            if (!(hlo[q] <= hhi[q])) {
                rg[q] = {0, uint16_t(kHierRangeSteps)};  // a virtual leaf: never entered
                continue;
            }
            rg[q].lo = uint16_t(hax.down(hlo[q]));
            rg[q].hi = uint16_t(hax.up(hhi[q]));
        }
        // Codes top down, each inside its parent's decoded box (what the traversal sees).
        HierQuad* base = quads.data() + hf.first / 4;
        std::vector<detail::DBox> parent(1), cur;
        for (int a = 0; a < 3; ++a) parent[0].lo[a] = hf.blo[a], parent[0].hi[a] = hf.bhi[a];
        std::vector<char> pvalid(1, 1), cvalid;
        for (int l = 1; l <= hf.K; ++l) {
            const int64_t first = hier_level_first(l), count = int64_t(1) << (2 * l);
            cur.assign(size_t(count), detail::DBox{});
            cvalid.assign(size_t(count), 0);
            for (int64_t q = 0; q < count; ++q) {
                HierQuad& qd = base[(first + q) / 4];
                const int c = int(q % 4);
                const Box& b = levels[size_t(l)][size_t(q)];
                const detail::DFrame fr(parent[size_t(q / 4)]);
                if (!pvalid[size_t(q / 4)]) {
                    detail::set_node_box(qd, c, fr, Box{});
                    continue;
                }
                detail::set_node_box(qd, c, fr, b);
                cvalid[size_t(q)] = fr.child(qd, c, cur[size_t(q)]);
            }
            parent.swap(cur);
            pvalid.swap(cvalid);
        }
        return rootb;
    }
};

// The bytes a HierScene at mesh m's levels would hold once built (`stored`: nodes, ranges,
// per-face records, the BVH, the tracer's levels and, with store_heights, the grid) and the
// most its build adds on top (`build`: the roots and the transient arrays of the `threads`
// largest faces, built at once), from plan's own layout, before anything proportional to
// N^2 is allocated: the bindings' memory guard. bad_face >= 0: plan would fail there (a leaf
// wider than kHierMaxLeaf).
struct HierPlanBytes {
    int64_t stored = 0, build = 0, bad_face = -1;
};
inline HierPlanBytes hier_plan_bytes(const MeshView& m, int leaf, double max_bytes_per_tri,
                                     bool store_heights, int threads) {
    HierScene sc;
    sc.mesh = m;
    HierPlanBytes r;
    if (!sc.layout(leaf, max_bytes_per_tri, r.bad_face)) return r;
    const int64_t F = m.num_faces;
    r.stored = sc.node_total() / 4 * int64_t(sizeof(HierQuad)) +
               sc.range_total() * int64_t(sizeof(HierRange)) +
               F * int64_t(sizeof(HierFace) + sizeof(double)) +
               (2 * F) * int64_t(sizeof(BvhNode)) + F * int64_t(sizeof(int32_t)) +
               F * 4 * int64_t(sizeof(int32_t));  // the tracer's levels N and edge_N
    if (store_heights) {
        for (int64_t f = 0; f < F; ++f) {
            const int64_t N = m.N[f];
            r.stored += (N + 1) * (N + 2) / 2 * int64_t(sizeof(double)) + 3 * N * int64_t(sizeof(V3));
        }
        r.stored += 2 * (F + 1) * int64_t(sizeof(int64_t));
    }
    std::vector<int64_t> per_face(static_cast<size_t>(F));
    for (int64_t f = 0; f < F; ++f) per_face[size_t(f)] = HierScene::build_face_bytes(sc.faces[size_t(f)].K);
    const int64_t at_once = std::min<int64_t>(std::max(resolve_threads(threads), 1), F);
    std::partial_sort(per_face.begin(), per_face.begin() + at_once, per_face.end(),
                      [](int64_t a, int64_t b) { return a > b; });
    // The roots' boxes and the BVH builder's scratch (a few boxes and indices per face).
    r.build = F * int64_t(2 * sizeof(Box) + 2 * sizeof(BvhNode));
    for (int64_t i = 0; i < at_once; ++i) r.build += per_face[size_t(i)];
    return r;
}

namespace detail {

// Bvh::traverse (bvh.hpp) over the faces' root boxes, the same tests in the same order (so
// the same faces are visited in the same order), written here so that it and the per-face
// walk inline into trace_hier_ray's clones.
template <class F>
HIER_INLINE void hier_top_traverse(const Bvh& bvh, const Ray& r, double& tbest, F&& visit) {
    if (bvh.prims.empty()) return;
    const BvhNode* nodes = bvh.nodes.data();
    auto slab = [&](const BvhNode& nd, double& t0) {
        t0 = r.tmin;
        double t1 = tbest;
        for (int a = 0; a < 3; ++a) {
            const double inv = r.inv_d[a], o = r.o[a];
            double ta = (double(nd.lo[a]) - o) * inv, tb = (double(nd.hi[a]) - o) * inv;
            if (ta > tb) std::swap(ta, tb);
            if (ta > t0) t0 = ta;
            if (tb < t1) t1 = tb;
            if (!(t0 <= t1)) return false;
        }
        return true;
    };
    int32_t stack[Bvh::kStack];
    int sp = 0;
    double t0;
    if (!slab(nodes[0], t0)) return;
    stack[sp++] = 0;
    while (sp > 0) {
        const BvhNode& nd = nodes[stack[--sp]];
        if (nd.count > 0) {
            for (int32_t i = 0; i < nd.count; ++i) visit(bvh.prims[size_t(nd.first + i)], tbest);
            continue;
        }
        // Both children at once, lane 0 the left: the scalar test's operations lane by lane
        // (the swap as a select, NaN ignored alike); computing all three axes before the
        // verdict changes nothing, since t0 only grows and t1 only shrinks.
        const BvhNode &L = nodes[nd.first], &R = nodes[nd.first + 1];
        HierV2 t0v = {r.tmin, r.tmin}, t1v = {tbest, tbest};
        for (int a = 0; a < 3; ++a) {
            const double inv = r.inv_d[a], o = r.o[a];
            const HierV2 lo = {double(L.lo[a]), double(R.lo[a])};
            const HierV2 hi = {double(L.hi[a]), double(R.hi[a])};
            const HierV2 ta = (lo - o) * inv, tb = (hi - o) * inv;
            const HierM2 sw = ta > tb;
            const HierV2 tn = sw ? tb : ta, tf = sw ? ta : tb;
            t0v = tn > t0v ? tn : t0v;
            t1v = tf < t1v ? tf : t1v;
        }
        const HierM2 in = t0v <= t1v;
        const bool hl = in[0] != 0, hr = in[1] != 0;
        const double la = t0v[0], ra = t0v[1];
        if (hl && hr) {
            if (la <= ra) {
                stack[sp++] = nd.first + 1;
                stack[sp++] = nd.first;
            } else {
                stack[sp++] = nd.first;
                stack[sp++] = nd.first + 1;
            }
        } else if (hl) {
            stack[sp++] = nd.first;
        } else if (hr) {
            stack[sp++] = nd.first + 1;
        }
    }
}

}  // namespace detail

// First hit of one ray over all base triangles.
HIER_CLONES inline void trace_hier_ray(const HierScene& sc, const Ray& r, HierHit& hit, HierStats& st) {
    hit.t = INFINITY;
    hit.prim = -1;
    hit.b = hit.c = 0;
    hit.normal = V3(0, 0, 0);
    hit.cells = hit.nodes = hit.faces = hit.subs = hit.leaves = 0;
    // Hits in the closed interval [t_min, t_max] (README): the leaf tests are t < t_best.
    double tbest = std::nextafter(r.tmax, INFINITY);
    detail::hier_top_traverse(sc.bvh, r, tbest,
                              [&](int32_t f, double& tb) HIER_LAMBDA_INLINE {
                                  sc.trace_face(f, r, hit, tb, st);
                              });
}

}  // namespace dispbench
