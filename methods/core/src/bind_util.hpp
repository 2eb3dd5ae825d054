// Binding helpers shared by the extension modules: numpy arrays in and out, nothing else.
#pragma once
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstdint>
#include <initializer_list>
#include <vector>

#include "dispbench/parallel.hpp"
#include "dispbench/ray.hpp"
#include "dispbench/scene_data.hpp"
#include "dispbench/vec.hpp"
#include "dispbench/checks.hpp"

namespace dispbench::bind {

namespace nb = nanobind;

template <class T>
using In = nb::ndarray<const T, nb::c_contig, nb::device::cpu>;

template <class T>
std::vector<T> copy(const In<T>& a) {
    if (!a.is_valid()) return {};
    const T* p = a.data();
    return std::vector<T>(p, p + a.size());
}

// A numpy array that owns a heap vector.
template <class T>
nb::ndarray<nb::numpy, T> out(std::vector<T>&& v, std::initializer_list<size_t> shape) {
    auto* heap = new std::vector<T>(std::move(v));
    nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
    return nb::ndarray<nb::numpy, T>(heap->data(), shape, owner);
}

// The four Hits arrays every tracer returns (t, prim, bary (b, c), unit normal), one row per
// ray, written by the kernels' threads and handed to numpy without a copy.
struct HitArrays {
    std::vector<double> t, bary, normal;
    std::vector<int32_t> prim;
    size_t n;

    explicit HitArrays(size_t rays) : t(rays), bary(2 * rays), normal(3 * rays), prim(rays), n(rays) {}

    void set(size_t i, double ti, int32_t p, double b, double c, V3 nrm) {
        t[i] = ti;
        prim[i] = p;
        bary[2 * i] = b;
        bary[2 * i + 1] = c;
        normal[3 * i] = nrm.x;
        normal[3 * i + 1] = nrm.y;
        normal[3 * i + 2] = nrm.z;
    }

    void into(nb::dict& r) {
        r["t"] = out(std::move(t), {n});
        r["prim"] = out(std::move(prim), {n});
        r["bary"] = out(std::move(bary), {n, 2});
        r["normal"] = out(std::move(normal), {n, 3});
    }
};

// Runs body(i, ray, thread) for every ray of a trace call, over `threads` threads, with the
// GIL released.
template <class F>
void for_each_ray(const In<double>& origins, const In<double>& dirs, const In<double>& tmin,
                  const In<double>& tmax, int threads, F&& body) {
    check::rays(origins.data(), origins.size(), dirs.data(), dirs.size(), tmin.data(),
                tmin.size(), tmax.data(), tmax.size());
    check::threads(threads);
    const double *o = origins.data(), *d = dirs.data(), *t0 = tmin.data(), *t1 = tmax.data();
    nb::gil_scoped_release release;
    parallel_for(int64_t(tmin.size()), threads, [&](int64_t b, int64_t e, int tid) {
        for (int64_t i = b; i < e; ++i)
            body(i, make_ray(load3(o + 3 * i), load3(d + 3 * i), t0[i], t1[i]), tid);
    });
}

// The scene arrays as compiled by dispbench.datasets (already validated and converted there).
inline SceneData scene_data(const In<double>& vertices, const In<double>& normals,
                            const In<int32_t>& faces, const In<double>& uv, const In<double>& h_lo,
                            const In<double>& h_hi, const In<int32_t>& N, const In<int32_t>& kind,
                            const In<int32_t>& param_off, const In<int32_t>& child_off,
                            const In<int32_t>& child_count, const In<int32_t>& children,
                            const In<double>& params) {
    SceneData s;
    s.vertices = copy(vertices);
    s.normals = copy(normals);
    s.faces = copy(faces);
    s.uv = copy(uv);
    s.h_lo = copy(h_lo);
    s.h_hi = copy(h_hi);
    s.N = copy(N);
    s.kind = copy(kind);
    s.param_off = copy(param_off);
    s.child_off = copy(child_off);
    s.child_count = copy(child_count);
    s.children = copy(children);
    s.params = copy(params);
    check::scene(s);
    s.finish();
    return s;
}

#define DISPBENCH_SCENE_ARGS                                                                 \
    nb::arg("vertices"), nb::arg("normals"), nb::arg("faces"), nb::arg("uv"), nb::arg("h_lo"), \
        nb::arg("h_hi"), nb::arg("N"), nb::arg("kind"), nb::arg("param_off"),                \
        nb::arg("child_off"), nb::arg("child_count"), nb::arg("children"), nb::arg("params")

}  // namespace dispbench::bind
