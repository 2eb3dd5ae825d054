// The binding of a native Embree kernel (embree_device.hpp), shared by the embree,
// embreegrid and embreesubdiv extensions: the scene at the tracer's levels, the kernel built
// with the GIL released, trace(origins, directions, tmin, tmax, threads, packet) returning the
// Hits arrays and stats, memory_bytes() and the build's measured figures.
//
// A kernel K provides
//   K(const MeshView&, const DispProgram&, params...)          all build work (Embree commit)
//   bool map(const Ray&, const RawHit&, MappedHit&) const       Embree hit -> base terms
//   RTCScene scene() const; const Device& device() const; size_t memory_bytes() const
//   bool refines() const      whether map refines in double (then timed apart: refine_s)
#pragma once
#include <nanobind/stl/string.h>

#include <optional>

#include "embree_device.hpp"
#include "tracer_binding.hpp"

namespace dispbench::bind {

template <class K>
class EmbreeTracer {
public:
    template <class... P>
    EmbreeTracer(const SceneData& scene, const In<int32_t>& N, const P&... params)
        : at_(scene, N) {
        nb::gil_scoped_release release;
        kernel_.emplace(at_.mesh(), at_.program(), params...);
    }

    nb::dict trace(const In<double>& origins, const In<double>& dirs, const In<double>& tmin,
                   const In<double>& tmax, int threads, int packet) {
        check::rays(origins.data(), origins.size(), dirs.data(), dirs.size(), tmin.data(),
                    tmin.size(), tmax.data(), tmax.size());
        check::threads(threads);
        const size_t n = tmin.size();
        HitArrays hits{n};
        embree::TraceStats st;
        {
            nb::gil_scoped_release release;
            const embree::HitOut out{hits.t.data(), hits.prim.data(), hits.bary.data(),
                                     hits.normal.data()};
            const K& k = *kernel_;
            st = embree::trace_rays(
                k.scene(), origins.data(), dirs.data(), tmin.data(), tmax.data(), int64_t(n),
                threads, packet,
                [&k](const Ray& r, const embree::RawHit& raw, embree::MappedHit& h) {
                    return k.map(r, raw, h);
                },
                out, k.refines());
        }
        nb::dict r;
        hits.into(r);
        r["retraced"] = st.retraced;
        r["dropped_below_t_min"] = st.dropped_below_t_min;
        r["degenerate"] = st.degenerate;
        r["refine_s"] = st.refine_s;
        return r;
    }

    size_t memory_bytes() const { return at_.memory_bytes() + kernel_->memory_bytes(); }
    int64_t embree_bytes() const { return kernel_->device().bytes(); }
    int64_t embree_peak_bytes() const { return kernel_->device().peak_bytes(); }
    bool native_packets(int k) const { return kernel_->device().native_packets(k); }
    const K& kernel() const { return *kernel_; }
    const SceneData& scene() const { return at_.scene(); }

private:
    LeveledScene at_;
    std::optional<K> kernel_;
};

// Binds EmbreeTracer<K> as `name`: __init__(scene, N, params...) with the parameters'
// nb::arg annotations, trace, memory_bytes, embree_bytes (the device monitor's current
// total), embree_peak_bytes, native_packets(k) and scene. The class is returned for more defs.
template <class K, class... P, class... Args>
nb::class_<EmbreeTracer<K>> embree_tracer(nb::module_& m, const char* name, const char* doc,
                                          const Args&... params) {
    using T = EmbreeTracer<K>;
    nb::class_<T> c(m, name, doc);
    c.def(nb::init<const SceneData&, const In<int32_t>&, P...>(), nb::arg("scene"), nb::arg("N"),
          params..., nb::keep_alive<1, 2>());
    c.def("trace", &T::trace, nb::arg("origins"), nb::arg("directions"), nb::arg("tmin"),
          nb::arg("tmax"), nb::arg("threads") = 0, nb::arg("packet") = 1);
    c.def("memory_bytes", &T::memory_bytes);
    c.def("embree_bytes", &T::embree_bytes);
    c.def("embree_peak_bytes", &T::embree_peak_bytes);
    c.def("native_packets", &T::native_packets, nb::arg("k"));
    c.def_prop_ro("scene", &T::scene, nb::rv_policy::reference);
    return c;
}

// The module-level helpers every native Embree extension has.
inline void embree_module_defs(nb::module_& m) {
    m.def("embree_version", &embree::library_version,
          "Version of the Embree library this extension is linked against.");
}

}  // namespace dispbench::bind
