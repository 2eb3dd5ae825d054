// The `cache` strategy (geometry caching after Pharr and Hanrahan 1996): the top level is the
// shell BVH `direct` uses (shell_scene.hpp); the first time a ray reaches a face's shell box,
// the face is tessellated at its level into a slot of a fixed arena, with a small BVH over its
// micro-triangles (face_bvh.hpp), and kept until evicted, least recently used first, when a
// new face needs a slot. Rays are traced one at a time in the order given.
//
// Exactness: when a face's box and slabs (ShellSlabs, shell_scene.hpp) are hit, its whole
// micro-triangle BVH is intersected, with no line-shell gating. Box and slabs bound the convex hull of the six
// shell corners, which holds every micro-triangle; the bilinear shell interval test is not
// conservative for micro-triangles reaching out of their columns across twisted walls, so it
// is not used here.
//
// Budget: every slot has the bytes of one face at the scene's largest level (points, cells,
// leaf corner lists, 4-wide BVH nodes, bookkeeping), so a budget of B bytes holds
// floor(B / slot_bytes) faces. Every buffer's size is non-decreasing in the level (for the
// wide nodes, face_wide_nodes(L^2), checked for every L up to 2000), so a face of a lower
// level fits the slot. The
// arena is allocated once at construction; nothing is allocated per ray or per tessellation.
//
// Threads: a FaceCache is written by every ray that uses it (LRU links, slots, stats), so it
// belongs to one thread of one trace call at a time; the binding (methods/cache/bind.cpp)
// gives each worker thread its own and lets one trace call at a time use them.
#pragma once
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "face_bvh.hpp"
#include "dispbench/shell_scene.hpp"

namespace dispbench {

// Bytes one cache slot needs at level N (what the budget is counted in).
inline int64_t face_slot_bytes(int N) {
    const int64_t n2 = int64_t(N) * N;
    return face_points(N) * 3 * int64_t(sizeof(double)) + n2 * int64_t(sizeof(uint32_t)) +
           n2 * 3 * int64_t(sizeof(uint32_t)) + n2 * 4 * int64_t(sizeof(uint8_t)) +
           face_wide_nodes(n2) * int64_t(sizeof(WideNode)) + 4 * int64_t(sizeof(int32_t));
}

struct CacheStats {
    int64_t tessellations = 0, evictions = 0, tess_ns = 0;
    int64_t tess_tris = 0;  // micro-triangles of the faces tessellated (for ns per micro-triangle)
    int64_t resident = 0, peak_resident = 0;
};

struct CacheHit : SurfaceHit {
    int32_t tessellated = 0;  // faces this ray tessellated (cache misses)
    int32_t faces = 0;        // faces whose box and slabs the ray met
    int32_t triangles = 0;    // micro-triangles tested
};

// One LRU cache of whole tessellated faces over a preallocated arena of `slots` slots.
class FaceCache {
public:
    FaceCache(int64_t num_faces, int max_level, int64_t slots)
        : N_(max_level), slots_(slots) {
        const int64_t n2 = int64_t(N_) * N_;
        pts_per_ = 3 * face_points(N_);
        cells_per_ = n2;
        nodes_per_ = face_wide_nodes(n2);
        points_.resize(size_t(slots * pts_per_));
        cells_.resize(size_t(slots * cells_per_));
        verts_.resize(size_t(slots * cells_per_ * 3));
        local_.resize(size_t(slots * cells_per_ * 4));
        wide_.resize(size_t(slots * nodes_per_));
        nodes_.resize(size_t(face_bvh_nodes(n2)));  // the binary BVH while a face is built
        face_of_.assign(size_t(slots), -1);
        prev_.assign(size_t(slots), -1);
        next_.assign(size_t(slots), -1);
        slot_of_.assign(size_t(num_faces), -1);
        scratch_.resize(size_t(n2));
        order_ = param_order_cells(N_);
        reset();
    }

    // Empties the cache (the arena stays allocated) and zeroes the stats.
    void reset() {
        for (int64_t s = 0; s < slots_; ++s) {
            if (face_of_[s] >= 0) slot_of_[face_of_[s]] = -1;
            face_of_[s] = -1;
        }
        head_ = tail_ = -1;
        used_ = 0;
        stats = CacheStats{};
    }
    // Zeroes the counts of a new trace and keeps the cached faces (a renderer's next frame).
    void new_trace() {
        stats = CacheStats{};
        stats.resident = stats.peak_resident = used_;
    }

    // The tessellated face f, tessellating it (and evicting the least recently used face if
    // the arena is full) when it is not resident.
    DISPBENCH_INLINE FaceGeom acquire(const MeshView& m, const DispProgram& prog, int32_t f,
                                      CacheHit& hit) {
        const int64_t s = slot_of_[f];
        if (s < 0) return fill(m, prog, f, hit);
        if (s != head_) {  // the head stays where it is
            unlink(s);
            push_front(s);
        }
        return geom(s, m.N[f]);
    }

    int64_t slots() const { return slots_; }
    size_t allocated_bytes() const {
        return points_.capacity() * sizeof(double) + cells_.capacity() * sizeof(uint32_t) +
               verts_.capacity() * sizeof(uint32_t) + local_.capacity() * sizeof(uint8_t) +
               nodes_.capacity() * sizeof(BvhNode) + wide_.capacity() * sizeof(WideNode) +
               (face_of_.capacity() + prev_.capacity() + next_.capacity() +
                slot_of_.capacity()) * sizeof(int32_t) +
               scratch_.capacity() * sizeof(FaceBuildItem) +
               order_.capacity() * sizeof(uint32_t);
    }

    CacheStats stats;

private:
    int N_;
    int64_t slots_, pts_per_, cells_per_, nodes_per_;
    std::vector<double> points_;
    std::vector<uint32_t> cells_, verts_;
    std::vector<uint8_t> local_;
    std::vector<BvhNode> nodes_;
    std::vector<WideNode> wide_;
    std::vector<int32_t> face_of_, prev_, next_;  // per slot: its face, LRU neighbours
    std::vector<int32_t> slot_of_;                // per face: its slot, or -1
    std::vector<FaceBuildItem> scratch_;
    std::vector<uint32_t> order_;                 // param_order_cells(N_)
    int64_t head_ = -1, tail_ = -1, used_ = 0;    // head = most recently used

    // A miss: a free slot, or the least recently used face's, filled with face f.
    __attribute__((noinline)) FaceGeom fill(const MeshView& m, const DispProgram& prog, int32_t f,
                                            CacheHit& hit) {
        int64_t s;
        if (used_ < slots_) {
            s = used_++;
            ++stats.resident;
            stats.peak_resident = std::max(stats.peak_resident, stats.resident);
        } else {
            s = tail_;
            unlink(s);
            slot_of_[face_of_[s]] = -1;
            ++stats.evictions;
        }
        face_of_[s] = f;
        slot_of_[f] = int32_t(s);
        push_front(s);
        FaceGeom g = geom(s, m.N[f]);
        const auto t0 = std::chrono::steady_clock::now();
        // Faces at the largest level take the precomputed parameter-space order (no per-face sort).
        build_face(m, prog, f, g, scratch_.data(), g.N == N_ ? order_.data() : nullptr);
        stats.tess_ns += std::chrono::duration_cast<std::chrono::nanoseconds>(
                             std::chrono::steady_clock::now() - t0).count();
        ++stats.tessellations;
        stats.tess_tris += int64_t(g.N) * g.N;
        ++hit.tessellated;
        return g;
    }

    FaceGeom geom(int64_t s, int N) {
        FaceGeom g;
        g.face = face_of_[s];
        g.N = N;
        g.points = points_.data() + s * pts_per_;
        g.cells = cells_.data() + s * cells_per_;
        g.verts = verts_.data() + s * cells_per_ * 3;
        g.local = local_.data() + s * cells_per_ * 4;
        g.nodes = nodes_.data();
        g.wide = wide_.data() + s * nodes_per_;
        return g;
    }
    void unlink(int64_t s) {
        const int32_t p = prev_[s], n = next_[s];
        if (p >= 0) next_[p] = n; else head_ = n;
        if (n >= 0) prev_[n] = p; else tail_ = p;
        prev_[s] = next_[s] = -1;
    }
    void push_front(int64_t s) {
        prev_[s] = -1;
        next_[s] = int32_t(head_);
        if (head_ >= 0) prev_[head_] = int32_t(s);
        head_ = s;
        if (tail_ < 0) tail_ = s;
    }
};

// Bytes a FaceCache(num_faces, N, slots) allocates, before it is made: what its
// allocated_bytes() reports once it is (the memory guard, methods/cache/method.py).
inline int64_t face_cache_bytes(int64_t num_faces, int N, int64_t slots) {
    const int64_t n2 = int64_t(N) * N;
    // The arena (FaceCache's constructor, array by array): points, cells, leaf corner lists,
    // local corner indices and the wide nodes per slot; the binary build scratch, the LRU
    // links, the face->slot map, the build items and the parameter-order cells once.
    return slots * (3 * face_points(N) * int64_t(sizeof(double)) +
                    n2 * int64_t(sizeof(uint32_t)) + 3 * n2 * int64_t(sizeof(uint32_t)) +
                    4 * n2 * int64_t(sizeof(uint8_t)) +
                    face_wide_nodes(n2) * int64_t(sizeof(WideNode)) +
                    3 * int64_t(sizeof(int32_t))) +
           face_bvh_nodes(n2) * int64_t(sizeof(BvhNode)) + num_faces * int64_t(sizeof(int32_t)) +
           n2 * int64_t(sizeof(FaceBuildItem)) + n2 * int64_t(sizeof(uint32_t));
}
// The peak of making `threads` such caches one after the other: all of them, plus the
// transient cells of param_order_cells while the last is made.
inline int64_t face_caches_peak_bytes(int64_t num_faces, int N, int64_t slots, int threads) {
    const int64_t n2 = int64_t(N) * N;
    return int64_t(threads) * face_cache_bytes(num_faces, N, slots) +
           n2 * int64_t(sizeof(detail::ParamCell) + sizeof(uint32_t));
}

// The shell BVH's two children of every inner node side by side, their boxes as doubles axis
// by axis (the exact values of the float boxes), so that one ray tests both in two lanes.
struct alignas(16) ChildPair {
    double lo[3][2], hi[3][2];
};

inline std::vector<ChildPair> child_pairs(const Bvh& bvh) {
    std::vector<ChildPair> out(bvh.nodes.size());
    for (size_t b = 0; b < bvh.nodes.size(); ++b) {
        const BvhNode& nd = bvh.nodes[b];
        if (nd.count > 0) continue;
        for (int c = 0; c < 2; ++c)
            for (int a = 0; a < 3; ++a) {
                out[b].lo[a][c] = double(bvh.nodes[size_t(nd.first + c)].lo[a]);
                out[b].hi[a][c] = double(bvh.nodes[size_t(nd.first + c)].hi[a]);
            }
    }
    return out;
}

// Bvh::traverse (bvh.hpp) over the shell BVH: Bvh::walk's order (the near child first by
// entry t, the left one on equal t) with both children of a node tested at once with
// Bvh::slab's exact operations (clip_slab_lanes, simd.hpp), so the faces are visited as direct
// visits them and ties between faces resolve alike (tests/cpp/test_core.cpp). The children are
// pushed without a branch on which were met (the stack entries past the new top are scratch):
// that branch was about a third of a ray's mispredicted branches (callgrind, N = 16).
template <class F>
DISPBENCH_INLINE void traverse_shells(const Bvh& bvh, const std::vector<ChildPair>& pairs,
                                      const FaceRay& fr, double& tbest, F&& visit) {
    if (bvh.prims.empty()) return;
    double root_t0;
    if (!fr.slab(bvh.nodes[0], tbest, root_t0)) return;
    const FaceV2 o[3] = {FaceV2{} + fr.o[0], FaceV2{} + fr.o[1], FaceV2{} + fr.o[2]};
    const FaceV2 inv[3] = {FaceV2{} + fr.inv[0], FaceV2{} + fr.inv[1], FaceV2{} + fr.inv[2]};
    int32_t stack[Bvh::kStack + 2];
    int sp = 0;
    stack[sp++] = 0;
    while (sp > 0) {
        const int32_t b = stack[--sp];
        const BvhNode& nd = bvh.nodes[size_t(b)];
        if (nd.count > 0) {
            for (int32_t i = 0; i < nd.count; ++i) visit(bvh.prims[size_t(nd.first + i)], tbest);
            continue;
        }
        const ChildPair& cp = pairs[size_t(b)];
        FaceV2 n = FaceV2{} + fr.tmin, f = FaceV2{} + tbest;
        for (int a = 0; a < 3; ++a) {
            FaceV2 lo, hi;
            std::memcpy(&lo, cp.lo[a], sizeof lo);
            std::memcpy(&hi, cp.hi[a], sizeof hi);
            clip_slab_lanes<FaceV2>((lo - o[a]) * inv[a], (hi - o[a]) * inv[a], n, f);
        }
        const FaceM2 in = n <= f;
        // Bvh::walk: both met -> push the far one, then the near one (left if la <= ra);
        // one met -> push it; none -> nothing. As 0/1 integers (the child's offset from the
        // left one), so that the compiler makes no branch of them.
        const uint32_t hl = uint32_t(in[0]) & 1u, hr = uint32_t(in[1]) & 1u, both = hl & hr;
        const uint32_t right_near = uint32_t(n[1] < n[0]);  // !(la <= ra): ordered (no NaN)
        const uint32_t near = (both & right_near) | ((both ^ 1u) & (hl ^ 1u));
        const uint32_t first = (both & (right_near ^ 1u)) | ((both ^ 1u) & near);
        stack[sp] = nd.first + int32_t(first);
        stack[sp + 1] = nd.first + int32_t(near);
        sp += int(hl + hr);
    }
}

// A face's four ShellSlabs (shell_scene.hpp) axis by axis, so that one ray tests the four in
// vector lanes.
struct alignas(32) SlabLanes {
    double ux[4], uy[4], uz[4], lo[4], hi[4], pad[4];
};

inline std::vector<SlabLanes> slab_lanes(const std::vector<ShellSlabs>& slabs) {
    std::vector<SlabLanes> out(slabs.size());
    for (size_t f = 0; f < slabs.size(); ++f)
        for (int k = 0; k < 4; ++k) {
            const ShellSlabs& s = slabs[f];
            out[f].ux[k] = s.u[k].x, out[f].uy[k] = s.u[k].y, out[f].uz[k] = s.u[k].z;
            out[f].lo[k] = s.lo[k], out[f].hi[k] = s.hi[k], out[f].pad[k] = s.pad[k];
        }
    return out;
}

// ShellSlabs::may_meet on the four slabs at once: every lane runs its slab's operations in
// their order (dot as vec.hpp sums it, the padded bounds, 1 / b, clip_slab's comparisons), a
// slab parallel to the ray (b == 0) decides alone as there and gives its lane NaN crossings,
// which clip_slab_lanes ignores. The verdict is the scalar one: the scalar test stops at the first
// slab that empties [t0, t1], but t0 only grows and t1 only shrinks, so the interval after all
// four slabs (the lanes' t0 maximised and t1 minimised in lane order, NaN-free) is empty
// exactly when some prefix's was; with all four slabs parallel the scalar test never looks at
// [t_min, t_best] (true even when t_best < t_min, which a trace never passes), and neither does
// this one.
DISPBENCH_INLINE bool may_meet_lanes(const SlabLanes& s, const Ray& r, double o1, double tbest) {
    FaceV4 ux, uy, uz, lo, hi, pad;
    std::memcpy(&ux, s.ux, sizeof ux), std::memcpy(&uy, s.uy, sizeof uy);
    std::memcpy(&uz, s.uz, sizeof uz), std::memcpy(&lo, s.lo, sizeof lo);
    std::memcpy(&hi, s.hi, sizeof hi), std::memcpy(&pad, s.pad, sizeof pad);
    const FaceV4 pk = pad * o1;
    const FaceV4 a = ux * r.o.x + uy * r.o.y + uz * r.o.z;
    const FaceV4 b = ux * r.d.x + uy * r.d.y + uz * r.d.z;
    const FaceV4 lo_k = lo - pk - a, hi_k = hi + pk - a;
    const FaceM4 par = b == 0;
    const FaceM4 out = par & ((lo_k > 0) | (hi_k < 0));
    if (out[0] | out[1] | out[2] | out[3]) return false;
    if (par[0] & par[1] & par[2] & par[3]) return true;  // no slab clipped [t0, t1], as there
    const FaceV4 inv = 1.0 / b, nan = FaceV4{} + NAN;
    FaceV4 t0 = FaceV4{} + r.tmin, t1 = FaceV4{} + tbest;
    clip_slab_lanes<FaceV4>(par ? nan : lo_k * inv, par ? nan : hi_k * inv, t0, t1);
    double n = t0[0], f = t1[0];
    for (int k = 1; k < 4; ++k) n = t0[k] > n ? t0[k] : n, f = t1[k] < f ? t1[k] : f;
    return n <= f;
}

// First hit of one ray: faces front to back through the shell BVH; a face whose slabs the ray
// meets is intersected through its cached micro-triangle BVH. Compiled twice (target_clones:
// AVX2 and baseline x86-64) with the per-node, per-face and per-leaf tests forced inline, so
// that their vector lanes run in AVX2 registers in one clone; both clones run the same IEEE
// operations.
DISPBENCH_CLONES inline void trace_cache_ray(const ShellScene& sc,
                                             const std::vector<ChildPair>& pairs,
                                             const std::vector<SlabLanes>& slabs,
                                             FaceCache& cache, const Ray& r, CacheHit& hit) {
    double tbest = start_hit(hit, r);
    const FaceRay fr(r);
    const double o1 = std::fabs(r.o.x) + std::fabs(r.o.y) + std::fabs(r.o.z);
    traverse_shells(sc.bvh, pairs, fr, tbest, [&](int32_t f, double& tb) DISPBENCH_LAMBDA_INLINE {
        // The shell's four slabs (the kit's ShellSlabs, direct's first test too): a face whose
        // slabs the ray misses is neither tessellated nor tested.
        if (!may_meet_lanes(slabs[size_t(f)], r, o1, tb)) return;
        ++hit.faces;
        const FaceGeom g = cache.acquire(sc.mesh, sc.prog, f, hit);
        FaceHit fh{};
        bool found = false;
        hit.triangles += intersect_face(g, fr, tb, fh, found);
        if (found) set_hit(hit, fh.t, f, fh.b, fh.c, fh.normal);
    });
}

}  // namespace dispbench
