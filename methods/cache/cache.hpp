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
#include <cstdint>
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
    FaceGeom acquire(const MeshView& m, const DispProgram& prog, int32_t f, CacheHit& hit) {
        int64_t s = slot_of_[f];
        if (s >= 0) {
            unlink(s);
            push_front(s);
            return geom(s, m.N[f]);
        }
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
// by axis (the exact values of the float boxes), so that one ray tests both in SSE2 lanes.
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

// Bvh::traverse (bvh.hpp) over the shell BVH, both children of a node tested at once with
// Bvh::slab's exact operations (the lane rule of detail::wide_slab): the same nodes in the same
// order (near child first by the same entry t), so the faces are visited as direct visits
// them and ties between faces resolve alike.
template <class F>
inline void traverse_shells(const Bvh& bvh, const std::vector<ChildPair>& pairs,
                            const FaceRay& fr, double& tbest, F&& visit) {
    auto root = [&](const BvhNode& nd, double tb) {
        double t0;
        return fr.slab(nd, tb, t0);
    };
    auto children = [&](int32_t b, const BvhNode&, double tb, bool& hl, bool& hr, double& la,
                        double& ra) {
        const ChildPair& cp = pairs[size_t(b)];
        __m128d n = _mm_set1_pd(fr.tmin), f = _mm_set1_pd(tb);
        for (int a = 0; a < 3; ++a) {
            const __m128d o = _mm_set1_pd(fr.o[a]), inv = _mm_set1_pd(fr.inv[a]);
            const __m128d ta = _mm_mul_pd(_mm_sub_pd(_mm_load_pd(cp.lo[a]), o), inv);
            const __m128d tb = _mm_mul_pd(_mm_sub_pd(_mm_load_pd(cp.hi[a]), o), inv);
            n = _mm_max_pd(_mm_min_pd(tb, ta), n);
            f = _mm_min_pd(_mm_max_pd(ta, tb), f);
        }
        const int m = _mm_movemask_pd(_mm_cmple_pd(n, f));
        hl = m & 1, hr = m & 2;
        la = _mm_cvtsd_f64(n), ra = _mm_cvtsd_f64(_mm_unpackhi_pd(n, n));
    };
    bvh.walk(tbest, root, children, visit);
}

// First hit of one ray: faces front to back through the shell BVH; a face whose slabs the ray
// meets is intersected through its cached micro-triangle BVH.
inline void trace_cache_ray(const ShellScene& sc, const std::vector<ChildPair>& pairs,
                            FaceCache& cache, const Ray& r, CacheHit& hit) {
    double tbest = start_hit(hit, r);
    const FaceRay fr(r);
    const double o1 = std::fabs(r.o.x) + std::fabs(r.o.y) + std::fabs(r.o.z);
    traverse_shells(sc.bvh, pairs, fr, tbest, [&](int32_t f, double& tb) {
        // The shell's four slabs (the kit's ShellSlabs, direct's first test too): a face whose
        // slabs the ray misses is neither tessellated nor tested.
        if (!sc.slabs[size_t(f)].may_meet(r, o1, tb)) return;
        ++hit.faces;
        const FaceGeom g = cache.acquire(sc.mesh, sc.prog, f, hit);
        FaceHit fh{};
        bool found = false;
        hit.triangles += intersect_face(g, fr, tb, fh, found);
        if (found) set_hit(hit, fh.t, f, fh.b, fh.c, fh.normal);
    });
}

}  // namespace dispbench
