// A bounding-volume hierarchy over axis-aligned boxes (binned SAH build, ordered traversal).
// Hand-written rather than Embree's: the walk must run inside our C++ kernel per primitive, and
// embreex exposes neither user geometry nor a C API to call back into.
#pragma once
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <vector>

#include "ray.hpp"
#include "simd.hpp"

namespace dispbench {

struct Box {
    V3 lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
    void grow(V3 p) { lo = vmin(lo, p), hi = vmax(hi, p); }
    void grow(const Box& b) { lo = vmin(lo, b.lo), hi = vmax(hi, b.hi); }
    double area() const {
        V3 e = hi - lo;
        return (e.x < 0) ? 0.0 : 2 * (e.x * e.y + e.y * e.z + e.z * e.x);
    }
    V3 center() const { return 0.5 * (lo + hi); }
};

// One axis of a slab test: orders the axis's two crossings (ta, tb) and narrows [t0, t1] to
// them; false once the interval is empty. A NaN crossing (0 * inf on a slab face) must not
// shrink the interval: the comparisons are written inside-out so that NaN leaves it as it is.
// Every slab test of the kit and the methods (slab_test, the cache's four-slab face hull) is
// built on it, so they decide alike.
DISPBENCH_INLINE bool clip_slab(double ta, double tb, double& t0, double& t1) {
    if (ta > tb) std::swap(ta, tb);
    if (ta > t0) t0 = ta;
    if (tb < t1) t1 = tb;
    return t0 <= t1;
}

// The slab test of an axis-aligned box against the ray's [tmin, tmax]: whether they meet, with
// the entry t0 and exit t1 (t0 is final only when they meet). Templated on the box's storage
// (anything with lo[3], hi[3]: BvhNode's floats, hier's double DBox) and on the ray's (o and
// inv = 1 / d as V3 or double[3]); the float corners are widened to double exactly, so every
// caller computes the same doubles. The wide tests (hier_codec.hpp's children_slab, the lanes
// of face_bvh.hpp's wide_slab, hier_traverse.hpp's and cache.hpp's two-child tests) run these
// operations lane by lane and are checked against this one (tests/cpp/test_core.cpp); they stay
// apart because a ray tests four (or two) children in one vector pass there.
template <class B, class V>
DISPBENCH_INLINE bool slab_test(const B& bx, const V& o, const V& inv, double tmin, double tmax,
                                double& t0, double& t1) {
    t0 = tmin;
    t1 = tmax;
    for (int a = 0; a < 3; ++a) {
        const double oa = o[a], ia = inv[a];
        if (!clip_slab((double(bx.lo[a]) - oa) * ia, (double(bx.hi[a]) - oa) * ia, t0, t1))
            return false;
    }
    return true;
}

struct BvhNode {
    float lo[3], hi[3];  // rounded outward from the double box
    int32_t first;        // leaf: first index into prims; inner: left child (right = first + 1)
    int32_t count;        // > 0 for a leaf
};

class Bvh {
public:
    // Depth bound. Below kSahDepth levels the split is binned SAH, which can peel off a few
    // primitives per level (exponentially spaced boxes: depth ~ n); from there on it is the
    // median split, which halves every node, so the depth never exceeds
    // kSahDepth + ceil(log2(n)) <= 40 + 31. Traversal pushes at most one node per level
    // plus one, so kStack entries always suffice (and the build's recursion is as deep).
    static constexpr int kSahDepth = 40;
    static constexpr int kStack = 128;
    static_assert(kSahDepth + 32 + 1 <= kStack, "the traversal stack must hold the deepest path");

    std::vector<BvhNode> nodes;
    std::vector<int32_t> prims;
    int depth = 0;  // of the deepest leaf (root = 0)

    // sah_depth: levels split by SAH before the median split takes over (tests lower it).
    void build(const std::vector<Box>& boxes, int sah_depth = kSahDepth) {
        sah_depth_ = std::clamp(sah_depth, 0, kSahDepth);
        const int32_t n = int32_t(boxes.size());
        prims.resize(n);
        for (int32_t i = 0; i < n; ++i) prims[i] = i;
        nodes.clear();
        nodes.reserve(2 * size_t(std::max(n, 1)));
        nodes.push_back({});
        boxes_ = &boxes;
        depth = 0;
        if (n == 0) {
            set_box(nodes[0], Box{});
            nodes[0].first = 0;
            nodes[0].count = 0;
            return;
        }
        split(0, 0, n, 0);
        boxes_ = nullptr;
    }

    size_t memory_bytes() const {
        return nodes.capacity() * sizeof(BvhNode) + prims.capacity() * sizeof(int32_t);
    }

    // Visits the primitives whose boxes the ray overlaps in [tmin, tbest], near first;
    // visit(prim, tbest) may lower tbest, which prunes the rest.
    template <class F>
    void traverse(const Ray& r, double& tbest, F&& visit) const {
        walk(
            tbest, [&](const BvhNode& nd, double tb) {
                double t0, t1;
                return slab(nd, r, tb, t0, t1);
            },
            [&](int32_t, const BvhNode& nd, double tb, bool& hl, bool& hr, double& la,
                double& ra) {
                double lb, rb;
                hl = slab(nodes[size_t(nd.first)], r, tb, la, lb);
                hr = slab(nodes[size_t(nd.first + 1)], r, tb, ra, rb);
            },
            visit);
    }

    // The ordered walk every traversal of a Bvh shares (traverse above, and the vector
    // variants in hier_traverse.hpp and cache.hpp, which test a node's two children at once):
    // root(node, tbest) tests the root's box; children(index, node, tbest, hl, hr, la, ra) tests
    // both children of an inner node (entered? entry t); visit(prim, tbest) may lower tbest.
    // The near child is taken first (the left one on equal entry t), so every variant visits
    // the same primitives in the same order.
    template <class Root, class Children, class F>
    DISPBENCH_INLINE void walk(double& tbest, Root&& root, Children&& children, F&& visit) const {
        if (prims.empty()) return;
        int32_t stack[kStack];
        int sp = 0;
        if (!root(nodes[0], tbest)) return;
        stack[sp++] = 0;
        while (sp > 0) {
            const int32_t b = stack[--sp];
            const BvhNode& nd = nodes[size_t(b)];
            if (nd.count > 0) {
                for (int32_t i = 0; i < nd.count; ++i) visit(prims[size_t(nd.first + i)], tbest);
                continue;
            }
            bool hl, hr;
            double la, ra;
            children(b, nd, tbest, hl, hr, la, ra);
            if (hl && hr) {
                // Push the far child first so the near one is processed next.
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

private:
    const std::vector<Box>* boxes_ = nullptr;
    int sah_depth_ = kSahDepth;

    static void set_box(BvhNode& nd, const Box& b) {
        for (int a = 0; a < 3; ++a) {
            nd.lo[a] = std::nextafter(float(b.lo[a]), -FLT_MAX);
            nd.hi[a] = std::nextafter(float(b.hi[a]), FLT_MAX);
        }
    }

public:
    static bool slab(const BvhNode& nd, const Ray& r, double tbest, double& t0, double& t1) {
        return slab_test(nd, r.o, r.inv_d, r.tmin, tbest, t0, t1);
    }

private:

    void split(int32_t node, int32_t begin, int32_t end, int level) {
        const std::vector<Box>& boxes = *boxes_;
        Box bounds, cbounds;
        for (int32_t i = begin; i < end; ++i) {
            bounds.grow(boxes[prims[i]]);
            cbounds.grow(boxes[prims[i]].center());
        }
        set_box(nodes[node], bounds);
        const int32_t n = end - begin;
        depth = std::max(depth, level);
        if (n <= 2) {
            nodes[node].first = begin;
            nodes[node].count = n;
            return;
        }
        // Binned SAH over the longest axis of the centroid bounds.
        constexpr int B = 16;
        V3 ext = cbounds.hi - cbounds.lo;
        int axis = (ext.x > ext.y) ? (ext.x > ext.z ? 0 : 2) : (ext.y > ext.z ? 1 : 2);
        double lo = cbounds.lo[axis], span = ext[axis];
        int32_t mid = begin + n / 2;
        if (span > 0 && level < sah_depth_) {
            Box bin[B];
            int cnt[B] = {0};
            auto bin_of = [&](int32_t p) {
                int b = int(B * (boxes[p].center()[axis] - lo) / span);
                return std::clamp(b, 0, B - 1);
            };
            for (int32_t i = begin; i < end; ++i) {
                int b = bin_of(prims[i]);
                bin[b].grow(boxes[prims[i]]);
                ++cnt[b];
            }
            double best = INFINITY;
            int best_b = -1;
            for (int s = 1; s < B; ++s) {
                Box l, r;
                int nl = 0, nr = 0;
                for (int b = 0; b < s; ++b) l.grow(bin[b]), nl += cnt[b];
                for (int b = s; b < B; ++b) r.grow(bin[b]), nr += cnt[b];
                if (nl == 0 || nr == 0) continue;
                double cost = l.area() * nl + r.area() * nr;
                if (cost < best) best = cost, best_b = s;
            }
            if (best_b > 0) {
                int32_t* first = prims.data() + begin;
                int32_t* part = std::partition(first, prims.data() + end,
                                               [&](int32_t p) { return bin_of(p) < best_b; });
                mid = int32_t(part - prims.data());
            }
        }
        // The median split: when SAH found no split, and below kSahDepth (see above).
        if (mid == begin || mid == end || level >= sah_depth_) {
            std::nth_element(prims.data() + begin, prims.data() + begin + n / 2,
                             prims.data() + end, [&](int32_t a, int32_t b) {
                                 return boxes[a].center()[axis] < boxes[b].center()[axis];
                             });
            mid = begin + n / 2;
        }
        int32_t left = int32_t(nodes.size());
        nodes.push_back({});
        nodes.push_back({});
        nodes[node].first = left;
        nodes[node].count = 0;
        split(left, begin, mid, level + 1);
        split(left + 1, mid, end, level + 1);
    }
};

}  // namespace dispbench
