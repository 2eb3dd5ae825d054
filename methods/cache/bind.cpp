// dispbench.methods.cache._cache: the geometry-caching tracer (cache.hpp) bound through the
// one tracer binding (tracer_binding.hpp): per-thread caches, fixed at construction, written
// by one trace call at a time.
#include <algorithm>
#include <mutex>
#include <stdexcept>
#include <string>

#include "cache.hpp"
#include "shell_kernel.hpp"

using namespace dispbench;
namespace nb = nanobind;

namespace {

// slots_per_thread faces in each of `threads` per-thread caches; with `keep` the cached faces
// stay from one trace to the next, else every trace starts empty (the arena stays allocated).
struct Cache : bind::ShellKernel {
    int threads;
    bool keep;
    int64_t slot_bytes = 0, peak_bytes = 0;
    std::vector<ChildPair> pairs;
    std::vector<SlabLanes> slabs;  // sc.slabs axis by axis
    std::vector<FaceCache> caches;
    std::mutex busy;

    Cache(const MeshView& m, const DispProgram& p, const bind::Cancel& cancel, int threads_,
          int64_t slots_per_thread, bool keep_)
        : ShellKernel(m, p), threads(resolve_threads(threads_)), keep(keep_) {
        int max_level = 1;
        for (int64_t f = 0; f < m.num_faces; ++f) max_level = std::max(max_level, m.N[f]);
        slot_bytes = face_slot_bytes(max_level);
        pairs = child_pairs(sc.bvh);
        slabs = slab_lanes(sc.slabs);
        caches.reserve(size_t(threads));
        for (int t = 0; t < threads; ++t) {
            // Each arena is zero-filled as it is allocated (seconds for gigabytes): Ctrl-C
            // stops between them.
            if (cancel) throw std::runtime_error("cache: build cancelled");
            caches.emplace_back(m.num_faces, max_level, slots_per_thread);
        }
    }
    int trace_threads(int t) const {
        if (resolve_threads(t) != threads)
            throw std::invalid_argument("threads: the caches were built for " +
                                        std::to_string(threads) + " thread(s)");
        return threads;
    }
    // The caches are what a trace call writes: a call holds `busy` over all of its rays and
    // its result, so calls from several Python threads run one after the other, each with the
    // whole budget (per-call caches would multiply the bytes held by the number of calls, and
    // allocate within the timed trace). The lock is taken with the GIL released: the call
    // holding it needs the GIL to finish.
    std::unique_lock<std::mutex> begin_trace() {
        std::unique_lock<std::mutex> lock(busy, std::defer_lock);
        {
            nb::gil_scoped_release release;
            lock.lock();
        }
        for (auto& c : caches) keep ? c.new_trace() : c.reset();
        return lock;
    }
    void trace(const Ray& r, int64_t, int tid, CacheHit& h, CacheStats&) {
        trace_cache_ray(sc, pairs, slabs, caches[size_t(tid)], r, h);
    }
    // The caches' own stats; peak bytes = resident slots at their peak, summed over threads.
    void end_trace(std::vector<CacheStats>& st, double wall_ns, nb::dict& r) {
        int64_t peak_slots = 0, tess_ns = 0, tess_tris = 0;
        for (size_t t = 0; t < caches.size(); ++t) {
            st[t] = caches[t].stats;
            peak_slots += caches[t].stats.peak_resident;
            tess_ns += caches[t].stats.tess_ns;
            tess_tris += caches[t].stats.tess_tris;
        }
        peak_bytes = std::max(peak_bytes, peak_slots * slot_bytes);
        r["peak_bytes"] = peak_slots * slot_bytes;
        r["tess_share"] = wall_ns > 0 ? double(tess_ns) / (wall_ns * threads) : 0.0;
        // A miss's price: tessellation and BVH build time per micro-triangle (NaN: none).
        // 0 when nothing was tessellated (stats are finite totals; the tables blank it then).
        r["tess_ns_per_tri"] = tess_tris > 0 ? double(tess_ns) / double(tess_tris) : 0.0;
    }
    // Shell BVH (with its slabs), its child pairs, the slabs' lanes and the peak bytes of
    // tessellated faces held by any trace so far.
    size_t memory_bytes() const {
        return sc.memory_bytes() + pairs.capacity() * sizeof(ChildPair) +
               slabs.capacity() * sizeof(SlabLanes) + size_t(peak_bytes);
    }
    size_t arena_bytes() const {
        size_t b = 0;
        for (const auto& c : caches) b += c.allocated_bytes();
        return b;
    }
    // Method.update: the shell BVH and slabs of the new heights, and no cached face kept (a
    // cached face holds the old micro-geometry; emptying every cache is the one invalidation
    // FaceCache offers, and with keep = False every trace starts empty anyway).
    void update(const MeshView& m, const DispProgram& p, const int32_t* faces, int64_t n,
                int threads_) {
        ShellKernel::update(m, p, faces, n, threads_);
        pairs = child_pairs(sc.bvh);  // the shell BVH was rebuilt: its child boxes with it
        slabs = slab_lanes(sc.slabs);
        for (auto& c : caches) c.reset();
    }
};

}  // namespace

NB_MODULE(_cache, m) {
    m.doc() = "Geometry caching: lazily tessellated faces in a bounded LRU cache.";
    m.def("face_slot_bytes", &face_slot_bytes, nb::arg("N"));
    m.def("face_cache_bytes", &face_cache_bytes, nb::arg("num_faces"), nb::arg("N"),
          nb::arg("slots"), "Bytes one thread's cache allocates (its arena and scratch).");
    m.def("face_caches_peak_bytes", &face_caches_peak_bytes, nb::arg("num_faces"), nb::arg("N"),
          nb::arg("slots"), nb::arg("threads"),
          "Peak bytes of making `threads` caches (the memory guard's estimate).");
    bind::tracer<Cache, int, int64_t, bool>(
        m, "CacheTracer", "Lazily tessellated faces of a SceneData at levels N, LRU-cached.",
        {{"tessellated", &CacheHit::tessellated}, {"faces", &CacheHit::faces},
         {"triangles", &CacheHit::triangles}},
        {{"tessellations", &CacheStats::tessellations}, {"evictions", &CacheStats::evictions}},
        nb::arg("threads"), nb::arg("slots_per_thread"), nb::arg("keep") = false)
        .def("slot_bytes", [](const bind::Tracer<Cache>& t) { return t.kernel().slot_bytes; })
        .def("arena_bytes", [](const bind::Tracer<Cache>& t) { return t.kernel().arena_bytes(); });
}
