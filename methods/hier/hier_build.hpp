// hier's scene and its build: the per-face plan (depth and leaf side within the byte
// budget), the exact padded leaf boxes and height ranges from the level-N grid, the codes
// top down, the top-level BVH; and the bytes a plan would take, for the memory guard.
#pragma once
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "dispbench/bvh.hpp"
#include "dispbench/grid.hpp"
#include "dispbench/mesh.hpp"
#include "dispbench/parallel.hpp"
#include "hier_codec.hpp"
#include "hier_layout.hpp"

namespace dispbench {

namespace detail {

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
                hoff[size_t(f) + 1] = hoff[size_t(f)] + face_points(N);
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

    // The sub-triangle of leaf q (level K): q's base-4 digits from the root down.
    detail::HierTri leaf_tri(int64_t f, int64_t q) const {
        const int K = faces[size_t(f)].K;
        detail::HierTri t = root(f);
        for (int l = K - 1; l >= 0; --l) t = detail::hier_child(t, int((q >> (2 * l)) & 3));
        return t;
    }

    // Visits the leaves of the subtree of t (depth levels below it, index q) in order.
    template <class F>
    static void for_each_leaf(const detail::HierTri& t, int depth, int64_t q, F&& visit) {
        if (depth == 0) {
            visit(t, q);
            return;
        }
        for (int c = 0; c < 4; ++c) for_each_leaf(detail::hier_child(t, c), depth - 1, 4 * q + c, visit);
    }

    // Largest |h| of the face's leaves (sizes the projection's rounding pad).
    double face_hmax(int64_t f) const { return fmax_[size_t(f)]; }

private:
    std::vector<double> fmax_;
    int64_t node_total_ = 0, range_total_ = 0;  // layout's totals: nodes and leaf ranges
    const std::atomic<bool>* cancel_ = nullptr;  // set during build
    bool cancelled() const { return cancel_ && cancel_->load(std::memory_order_relaxed); }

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
            r.stored += face_points(N) * int64_t(sizeof(double)) + 3 * N * int64_t(sizeof(V3));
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

}  // namespace dispbench
