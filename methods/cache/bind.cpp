// dispbench.methods.cache._cache: thin binding of the geometry-caching tracer.
#include <nanobind/stl/string.h>

#include <algorithm>
#include <chrono>

#include "../core/src/bind_util.hpp"
#include "dispbench/cache.hpp"
#include "dispbench/parallel.hpp"

namespace nb = nanobind;
using namespace dispbench;
using bind::In;

namespace {

class CacheTracer {
public:
    // slots_per_thread faces in each of `threads` per-thread caches (see cache.hpp).
    CacheTracer(SceneData data, int threads, int64_t slots_per_thread)
        : data_(std::move(data)), threads_(resolve_threads(threads)) {
        sc_.mesh = data_.mesh();
        sc_.prog = data_.program();
        nb::gil_scoped_release release;
        sc_.build();
        int max_level = 1;
        for (int64_t f = 0; f < sc_.mesh.num_faces; ++f) max_level = std::max(max_level, sc_.mesh.N[f]);
        slot_bytes_ = face_slot_bytes(max_level);
        slabs_ = all_face_slabs(sc_.mesh);
        caches_.reserve(size_t(threads_));
        for (int t = 0; t < threads_; ++t)
            caches_.emplace_back(sc_.mesh.num_faces, max_level, slots_per_thread);
    }

    nb::dict trace(In<double> origins, In<double> dirs, In<double> tmin, In<double> tmax,
                   int threads, bool keep) {
        if (resolve_threads(threads) != threads_)
            throw std::invalid_argument("threads: the caches were built for " +
                                        std::to_string(threads_) + " thread(s)");
        const int64_t n = int64_t(tmin.size());
        bind::HitArrays hits{size_t(n)};
        std::vector<int32_t> tess(n), faces(n), tris(n);
        for (auto& c : caches_) keep ? c.new_trace() : c.reset();
        const auto t0 = std::chrono::steady_clock::now();
        bind::for_each_ray(origins, dirs, tmin, tmax, threads_, [&](int64_t i, const Ray& r, int tid) {
            CacheHit h;
            trace_cache_ray(sc_, slabs_, caches_[size_t(tid)], r, h);
            hits.set(size_t(i), h.t, h.prim, h.b, h.c, h.normal);
            tess[i] = h.tessellated;
            faces[i] = h.faces;
            tris[i] = h.triangles;
        });
        const double wall_ns = double(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                          std::chrono::steady_clock::now() - t0).count());
        CacheStats total;
        int64_t peak_slots = 0;
        for (const auto& c : caches_) {
            total.tessellations += c.stats.tessellations;
            total.evictions += c.stats.evictions;
            total.tess_ns += c.stats.tess_ns;
            peak_slots += c.stats.peak_resident;
        }
        peak_bytes_ = std::max(peak_bytes_, peak_slots * slot_bytes_);
        const size_t N = size_t(n);
        nb::dict r;
        hits.into(r);
        r["tessellated"] = bind::out(std::move(tess), {N});
        r["faces"] = bind::out(std::move(faces), {N});
        r["triangles"] = bind::out(std::move(tris), {N});
        r["tessellations"] = total.tessellations;
        r["evictions"] = total.evictions;
        r["peak_bytes"] = peak_slots * slot_bytes_;
        r["tess_share"] = wall_ns > 0 ? double(total.tess_ns) / (wall_ns * threads_) : 0.0;
        return r;
    }

    // Base mesh, shell BVH and the peak bytes of tessellated faces held by any trace so far.
    size_t memory_bytes() const {
        return data_.memory_bytes() + sc_.memory_bytes() + slabs_.capacity() * sizeof(FaceSlabs) +
               size_t(peak_bytes_);
    }
    int64_t slot_bytes() const { return slot_bytes_; }
    size_t arena_bytes() const {
        size_t b = 0;
        for (const auto& c : caches_) b += c.allocated_bytes();
        return b;
    }

private:
    SceneData data_;
    ShellScene sc_;
    int threads_;
    int64_t slot_bytes_ = 0, peak_bytes_ = 0;
    std::vector<FaceSlabs> slabs_;
    std::vector<FaceCache> caches_;
};

}  // namespace

NB_MODULE(_cache, m) {
    m.doc() = "Geometry caching: lazily tessellated faces in a bounded LRU cache.";
    m.def("face_slot_bytes", &face_slot_bytes, nb::arg("N"));
    nb::class_<CacheTracer>(m, "CacheTracer")
        .def(
            "__init__",
            [](CacheTracer* self, In<double> v, In<double> n, In<int32_t> f, In<double> uv,
               In<double> lo, In<double> hi, In<int32_t> N, In<int32_t> kind, In<int32_t> po,
               In<int32_t> co, In<int32_t> cc, In<int32_t> ch, In<double> par, int threads,
               int64_t slots_per_thread) {
                new (self) CacheTracer(bind::scene_data(v, n, f, uv, lo, hi, N, kind, po, co, cc,
                                                        ch, par), threads, slots_per_thread);
            },
            DISPBENCH_SCENE_ARGS, nb::arg("threads"), nb::arg("slots_per_thread"))
        .def("trace", &CacheTracer::trace, nb::arg("origins"), nb::arg("directions"),
             nb::arg("tmin"), nb::arg("tmax"), nb::arg("threads") = 0, nb::arg("keep") = false)
        .def("memory_bytes", &CacheTracer::memory_bytes)
        .def("slot_bytes", &CacheTracer::slot_bytes)
        .def("arena_bytes", &CacheTracer::arena_bytes);
}
