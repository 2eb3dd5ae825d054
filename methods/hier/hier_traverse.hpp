// hier's traversal of the trees: front to back over the top-level BVH of root boxes, then
// per face the fixed-stack walk of the coded nodes down to the leaves (hier_leaf.hpp).
#pragma once
#include <cmath>
#include <cstdint>

#include "dispbench/bvh.hpp"
#include "dispbench/ray.hpp"
#include "hier_build.hpp"
#include "hier_codec.hpp"
#include "hier_leaf.hpp"

namespace dispbench {

namespace detail {

// The whole face leaf by leaf (the stack-overflow fallback; unreachable by construction).
inline void hier_test_leaf_flat(const HierScene& sc, int64_t f, const FaceProj& fp, const Ray& r,
                                HierHit& hit, double& tbest) {
    const HierFace& hf = sc.faces[size_t(f)];
    HierScene::for_each_leaf(sc.root(f), hf.K, 0, [&](const detail::HierTri& t, int64_t q) {
        hier_test_leaf(sc, f, t, q, fp, r, hit, tbest);
    });
}

HIER_INLINE void hier_trace_face(const HierScene& sc, int64_t f, const Ray& r, HierHit& hit,
                                 double& tbest, HierStats& st) {
    const HierFace& hf = sc.faces[size_t(f)];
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
        if (!have_fp) fp = detail::face_proj(sc.mesh, f, r, sc.face_hmax(f)), have_fp = true;
        hier_test_leaf(sc, f, t, q, fp, r, hit, tbest);
    };
    if (hf.K == 0) {
        leaf(sc.root(f), 0);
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
    const HierQuad* base = sc.quads.data() + hf.first / 4;
    while (sp > 0) {
        --sp;
        if (stack[sp].t0 > tbest) continue;
        const int level = stack[sp].level;
        const int64_t q = stack[sp].q;
        if (level == hf.K) {
            leaf(sc.leaf_tri(f, q), q);
            continue;
        }
        // Node q's children are 4q .. 4q + 3 of the next level: one quad.
        const int64_t quad = (hier_level_first(level + 1) + 4 * q) / 4;
        const detail::DFrame fr(stack[sp].b);
        // Children entered, decoded straight into the stack, then ordered nearest last.
        if (sp + 4 > kStack) {
            ++st.overruns;  // never by construction; counted, and the face is searched flat
            if (!have_fp) fp = detail::face_proj(sc.mesh, f, r, sc.face_hmax(f)), have_fp = true;
            hier_test_leaf_flat(sc, f, fp, r, hit, tbest);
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

// Bvh::traverse (bvh.hpp) over the faces' root boxes, the same tests in the same order (so
// the same faces are visited in the same order), written here so that it and the per-face
// walk inline into trace_hier_ray's clones.
template <class F>
HIER_INLINE void hier_top_traverse(const Bvh& bvh, const Ray& r, double& tbest, F&& visit) {
    const BvhNode* nodes = bvh.nodes.data();
    // The ray's fields by axis as arrays (V3::operator[] is a branch chain in these loops).
    const double ro[3] = {r.o.x, r.o.y, r.o.z}, ri[3] = {r.inv_d.x, r.inv_d.y, r.inv_d.z};
    auto root = [&](const BvhNode& nd, double tb) HIER_LAMBDA_INLINE {
        double t0, t1;
        return slab_test(nd, ro, ri, r.tmin, tb, t0, t1);
    };
    // Both children at once, lane 0 the left: the scalar test's operations lane by lane
    // (the swap as a select, NaN ignored alike); computing all three axes before the
    // verdict changes nothing, since t0 only grows and t1 only shrinks.
    auto children = [&](int32_t, const BvhNode& nd, double tlim, bool& hl, bool& hr, double& la,
                        double& ra) HIER_LAMBDA_INLINE {
        const BvhNode &L = nodes[nd.first], &R = nodes[nd.first + 1];
        HierV2 t0v = {r.tmin, r.tmin}, t1v = {tlim, tlim};
        for (int a = 0; a < 3; ++a) {
            const double inv = ri[a], o = ro[a];
            const HierV2 lo = {double(L.lo[a]), double(R.lo[a])};
            const HierV2 hi = {double(L.hi[a]), double(R.hi[a])};
            clip_slab_lanes<HierV2>((lo - o) * inv, (hi - o) * inv, t0v, t1v);
        }
        const HierM2 in = t0v <= t1v;
        hl = in[0] != 0, hr = in[1] != 0;
        la = t0v[0], ra = t0v[1];
    };
    bvh.walk(tbest, root, children, visit);
}

}  // namespace detail

// First hit of one ray over all base triangles.
HIER_CLONES inline void trace_hier_ray(const HierScene& sc, const Ray& r, HierHit& hit, HierStats& st) {
    double tbest = start_hit(hit, r);
    detail::hier_top_traverse(sc.bvh, r, tbest,
                              [&](int32_t f, double& tb) HIER_LAMBDA_INLINE {
                                  detail::hier_trace_face(sc, f, r, hit, tb, st);
                              });
}

}  // namespace dispbench
