// `hier`: the level-N micro-surface of `direct` (every point from grid_point, grid.hpp), traced
// through an implicit quadtree over each base triangle's barycentric grid.
//
// Tree. Face f at level N gets a virtual grid of side M = L 2^K >= N (K levels below the root,
// leaves L cells a side). The real grid is the corner of the virtual one at virtual corner 0:
// real point (i, j, k) is virtual (i + M - N, j, k). A node is a sub-triangle of the virtual
// grid, upright (points x >= a componentwise, side s) or inverted (points x <= c); its four
// children are the three corner sub-triangles and the inverted centre one. Nodes are stored in
// level order without pointers (children of node q at level l are 4q .. 4q + 3 at level l + 1);
// the root lives in the top-level BVH as the face's box and is not stored.
//
// Bounds (exact by construction). A leaf's box is the axis-aligned box of the displaced points
// S of its real grid points, as grid_point returns them: every micro-triangle of the leaf is
// the convex hull of three of them, so it lies in the box, whatever the normals' twist and
// including the points snapped to a coarser neighbour's edge (which are not convex
// combinations of the node's corners, so no prism-of-heights argument would cover them). A
// parent's box is the union of its children's. Boxes are padded by 1e-9 of their magnitude and
// extent (far above the slab test's rounding) and rounded outward to float (24 bytes a node).
// Virtual nodes with no real cell get an empty box, which no ray enters.
//
// Traversal. Front to back over the top-level BVH of root boxes, then per face a fixed stack:
// a node's children are slab-tested, the ones entered are pushed far first, and a popped node
// whose entry t passed the best hit is dropped. A leaf tests every one of its real cells'
// micro-triangles with the watertight test of direct (intersect_triangle, ray.hpp) with corners
// in direct's cell order (so t, the barycentrics and the normal's orientation come out as
// direct's for the same cell). Since every micro-triangle lies in its leaf's box and every
// leaf's box in its ancestors', a nearer hit can only be pruned if its own box's entry is past
// the best t: the first hit is exact, not a heuristic.
#pragma once
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <vector>

#include "adjacency.hpp"
#include "bvh.hpp"
#include "grid.hpp"
#include "mesh.hpp"
#include "parallel.hpp"

namespace dispbench {

// Largest leaf side the fixed per-ray row buffers hold.
constexpr int kHierMaxLeaf = 64;

struct HierHit {
    double t;
    int32_t prim;
    double b, c;  // base barycentrics of the hit
    V3 normal;    // unit geometric normal of the micro-triangle
    int32_t cells = 0, nodes = 0, faces = 0;
};

struct HierStats {
    int64_t overruns = 0;  // stack overflows (impossible by construction: depth <= 3K + 4)
};

struct HierNode {
    float lo[3], hi[3];
};

struct HierFace {
    int64_t first = 0;  // index of this face's level-1 nodes in HierScene::nodes
    int32_t K = 0;      // levels below the root
    int32_t L = 1;      // leaf side in cells
    int32_t M = 1;      // virtual grid side, L 2^K
};

// Number of stored nodes (levels 1 .. K) of a tree of depth K.
inline int64_t hier_node_count(int K) { return 4 * ((int64_t(1) << (2 * K)) - 1) / 3; }
// First index of level l (>= 1) inside a face's nodes.
inline int64_t hier_level_first(int l) { return hier_node_count(l - 1); }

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
    bool real;
};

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

inline LeafPoint hier_point(const MeshView& m, const DispProgram& prog, int64_t f, int N, int M,
                            int x0, int x1, int x2) {
    LeafPoint p;
    p.real = x0 >= M - N;
    if (!p.real) return p;
    const GridPoint g = grid_point(m, prog, f, N, x0 - (M - N), x1, x2);
    p.S = g.S;
    p.b = g.bary[1];
    p.c = g.bary[2];
    return p;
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

// Padded and rounded outward to float; an empty box (a virtual node) is marked lo > hi.
inline void set_node_box(HierNode& nd, const Box& b) {
    if (!(b.lo.x <= b.hi.x)) {
        for (int a = 0; a < 3; ++a) nd.lo[a] = 1.0f, nd.hi[a] = -1.0f;
        return;
    }
    const Box p = padded(b);
    for (int a = 0; a < 3; ++a) {
        nd.lo[a] = std::nextafter(float(p.lo[a]), -FLT_MAX);
        nd.hi[a] = std::nextafter(float(p.hi[a]), FLT_MAX);
    }
}

inline bool node_slab(const HierNode& nd, const Ray& r, double tbest, double& t0) {
    if (nd.lo[0] > nd.hi[0]) return false;
    t0 = r.tmin;
    double t1 = tbest;
    for (int a = 0; a < 3; ++a) {
        const double inv = r.inv_d[a], o = r.o[a];
        double ta = (double(nd.lo[a]) - o) * inv, tb = (double(nd.hi[a]) - o) * inv;
        if (ta > tb) std::swap(ta, tb);
        // NaN (0 * inf on a slab face) must not shrink the interval: test inside-out.
        if (ta > t0) t0 = ta;
        if (tb < t1) t1 = tb;
        if (!(t0 <= t1)) return false;
    }
    return true;
}

}  // namespace detail

struct HierScene {
    MeshView mesh;
    DispProgram prog;
    std::vector<HierFace> faces;
    std::vector<HierNode> nodes;
    Bvh bvh;

    // Depth per face: the smallest K with leaves of at most `leaf` cells a side, reduced while
    // the nodes would take more than max_bytes_per_tri per micro-triangle. False (and the face
    // in bad_face) when a face would need leaves wider than kHierMaxLeaf.
    bool plan(int leaf, double max_bytes_per_tri, int64_t& bad_face) {
        faces.assign(size_t(mesh.num_faces), HierFace{});
        int64_t off = 0;
        for (int64_t f = 0; f < mesh.num_faces; ++f) {
            const int N = mesh.N[f];
            int K = 0;
            while ((int64_t(leaf) << K) < N) ++K;
            const double budget = max_bytes_per_tri * double(N) * double(N);
            while (K > 0 && double(hier_node_count(K)) * sizeof(HierNode) > budget) --K;
            HierFace& hf = faces[size_t(f)];
            hf.K = K;
            hf.L = int((int64_t(N) + (int64_t(1) << K) - 1) >> K);
            hf.M = hf.L << K;
            hf.first = off;
            off += hier_node_count(K);
            if (hf.L > kHierMaxLeaf) {
                bad_face = f;
                return false;
            }
        }
        nodes.assign(size_t(off), HierNode{});
        return true;
    }

    // Leaf boxes from the level-N grid (faces in parallel), parents as unions, then the BVH.
    void build(int threads) {
        std::vector<Box> roots(size_t(mesh.num_faces));
        parallel_for(mesh.num_faces, threads, [&](int64_t b, int64_t e, int) {
            for (int64_t f = b; f < e; ++f) roots[size_t(f)] = detail::padded(build_face(f));
        }, 1);
        bvh.build(roots);
    }

    size_t node_bytes() const { return nodes.capacity() * sizeof(HierNode); }
    size_t memory_bytes() const {
        return node_bytes() + faces.capacity() * sizeof(HierFace) + bvh.memory_bytes();
    }

    detail::HierTri root(int64_t f) const {
        const HierFace& hf = faces[size_t(f)];
        return {{0, 0, 0}, hf.M, true};
    }

    // Tests every real micro-triangle of sub-triangle t of face f; true if one gave a nearer
    // hit. Rows of points are kept two at a time, so nothing is allocated.
    bool test_leaf(int64_t f, const detail::HierTri& t, const Ray& r, HierHit& hit,
                   double& tbest) const {
        const int N = mesh.N[f], M = faces[size_t(f)].M;
        detail::LeafPoint rows[2][kHierMaxLeaf + 1];
        const int sg = t.up ? 1 : -1;
        auto fill = [&](detail::LeafPoint* row, int v) {
            const int x2 = t.v[2] + sg * v;
            for (int u = 0; u + v <= t.s; ++u) {
                const int x1 = t.v[1] + sg * u;
                row[u] = detail::hier_point(mesh, prog, f, N, M, M - x1 - x2, x1, x2);
            }
        };
        bool better = false;
        fill(rows[0], 0);
        for (int v = 0; v < t.s; ++v) {
            const detail::LeafPoint* p0 = rows[v & 1];
            detail::LeafPoint* p1 = rows[(v + 1) & 1];
            fill(p1, v + 1);
            for (int u = 0; u + v < t.s; ++u) {
                // Cell A: local (u, v), (u + 1, v), (u, v + 1); cell B: (u + 1, v),
                // (u + 1, v + 1), (u, v + 1). Upright, A is a lower cell of the face and B an
                // upper one; inverted, the other way round. Corners in direct's order.
                // The same local order is direct's corner order in both cases.
                better |= test_cell(f, p0[u], p0[u + 1], p1[u], r, hit, tbest);
                if (u + v + 1 < t.s)
                    better |= test_cell(f, p1[u + 1], p1[u], p0[u + 1], r, hit, tbest);
            }
        }
        return better;
    }

    void trace_face(int64_t f, const Ray& r, HierHit& hit, double& tbest,
                    HierStats& st) const {
        ++hit.faces;
        const HierFace& hf = faces[size_t(f)];
        if (hf.K == 0) {
            test_leaf(f, root(f), r, hit, tbest);
            return;
        }
        struct Entry {
            detail::HierTri t;
            int64_t q;  // index within its level
            int level;
            double t0;
        };
        constexpr int kStack = 3 * 24 + 8;
        Entry stack[kStack];
        int sp = 0;
        stack[sp++] = {root(f), 0, 0, r.tmin};
        const HierNode* base = nodes.data() + hf.first;
        while (sp > 0) {
            const Entry e = stack[--sp];
            if (e.t0 > tbest) continue;
            if (e.level == hf.K) {
                test_leaf(f, e.t, r, hit, tbest);
                continue;
            }
            // Children entered, nearest last on the stack.
            const int64_t first = hier_level_first(e.level + 1) + 4 * e.q;
            Entry ch[4];
            int n = 0;
            for (int c = 0; c < 4; ++c) {
                ++hit.nodes;
                double t0;
                if (!detail::node_slab(base[first + c], r, tbest, t0)) continue;
                Entry x{detail::hier_child(e.t, c), 4 * e.q + c, e.level + 1, t0};
                int k = n++;
                while (k > 0 && ch[k - 1].t0 < t0) ch[k] = ch[k - 1], --k;
                ch[k] = x;
            }
            if (sp + n > kStack) {
                ++st.overruns;  // never by construction; counted, and the face is searched flat
                test_leaf_flat(f, r, hit, tbest);
                return;
            }
            for (int k = 0; k < n; ++k) stack[sp++] = ch[k];
        }
    }

private:
    bool test_cell(int64_t f, const detail::LeafPoint& a, const detail::LeafPoint& b,
                   const detail::LeafPoint& c, const Ray& r, HierHit& hit,
                   double& tbest) const {
        if (!(a.real && b.real && c.real)) return false;
        ++hit.cells;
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

    // The whole face leaf by leaf (the stack-overflow fallback; unreachable by construction).
    void test_leaf_flat(int64_t f, const Ray& r, HierHit& hit, double& tbest) const {
        const HierFace& hf = faces[size_t(f)];
        for_each_leaf(root(f), hf.K, 0, [&](const detail::HierTri& t, int64_t) {
            test_leaf(f, t, r, hit, tbest);
        });
    }

    template <class F>
    static void for_each_leaf(const detail::HierTri& t, int depth, int64_t q, F&& visit) {
        if (depth == 0) {
            visit(t, q);
            return;
        }
        for (int c = 0; c < 4; ++c) for_each_leaf(detail::hier_child(t, c), depth - 1, 4 * q + c, visit);
    }

    Box build_face(int64_t f) {
        const HierFace& hf = faces[size_t(f)];
        const int N = mesh.N[f], M = hf.M;
        auto leaf_box = [&](const detail::HierTri& t) {
            Box b;
            detail::hier_rows(t, M, [&](int, int, int x0, int x1, int x2) {
                if (x0 < M - N) return;
                b.grow(detail::hier_point(mesh, prog, f, N, M, x0, x1, x2).S);
            });
            return b;
        };
        if (hf.K == 0) return leaf_box(root(f));
        HierNode* base = nodes.data() + hf.first;
        // Leaf boxes (kept in double until their parents are formed), then level by level up.
        std::vector<Box> level(size_t(1) << (2 * hf.K));
        for_each_leaf(root(f), hf.K, 0, [&](const detail::HierTri& t, int64_t q) {
            level[size_t(q)] = leaf_box(t);
        });
        for (int l = hf.K; l >= 1; --l) {
            const int64_t first = hier_level_first(l), count = int64_t(1) << (2 * l);
            for (int64_t q = 0; q < count; ++q) detail::set_node_box(base[first + q], level[size_t(q)]);
            std::vector<Box> up(size_t(count / 4));
            for (int64_t q = 0; q < count; ++q) up[size_t(q / 4)].grow(level[size_t(q)]);
            level.swap(up);
        }
        return level[0];
    }
};

// First hit of one ray over all base triangles.
inline void trace_hier_ray(const HierScene& sc, const Ray& r, HierHit& hit, HierStats& st) {
    hit.t = INFINITY;
    hit.prim = -1;
    hit.b = hit.c = 0;
    hit.normal = V3(0, 0, 0);
    hit.cells = hit.nodes = hit.faces = 0;
    double tbest = r.tmax;
    sc.bvh.traverse(r, tbest, [&](int32_t f, double& tb) { sc.trace_face(f, r, hit, tb, st); });
}

}  // namespace dispbench
