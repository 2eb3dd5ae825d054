// dispbench.datasets._displacement: the data floor's C++ (datasets/core/include) bound for
// scene preparation: the scene's arrays as one SceneData object (built once per Scene and
// shared by every tracer, which the method extensions accept as a bound type), per-face bounds
// and height checks. Includes datasets/core headers only: the data floor imports no method.
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <initializer_list>
#include <utility>

#include "bind_arrays.hpp"
#include "dispbench/checks.hpp"
#include "dispbench/grid.hpp"
#include "dispbench/parallel.hpp"

namespace nb = nanobind;
using namespace dispbench;
using bind::In;

namespace {

// A SceneData array and the argument it is copied from.
template <class T>
using Field = std::pair<std::vector<T>*, const In<T>*>;

// Bounds go in once: tracers build shells from them, so they never change afterwards.
void set_bounds(SceneData& s, const In<double>& h_lo, const In<double>& h_hi) {
    if (!s.h_lo.empty() || !s.h_hi.empty())
        throw std::invalid_argument("scene: h_lo and h_hi are already set");
    s.h_lo = bind::copy(h_lo);
    s.h_hi = bind::copy(h_hi);
    try {
        check::scene(s, true);
    } catch (...) {
        s.h_lo.clear();
        s.h_hi.clear();
        throw;
    }
}

nb::tuple face_bounds(const SceneData& s, int threads, bool with_proven) {
    const MeshView mv = s.mesh();
    const DispProgram prog = s.program();
    std::vector<double> lo(mv.num_faces), hi(mv.num_faces);
    std::vector<uint8_t> proven(mv.num_faces);
    const disp::RefineOptions opt = face_bound_options(prog, mv.num_faces);
    {
        nb::gil_scoped_release release;
        parallel_for(mv.num_faces, threads, [&](int64_t b, int64_t e, int) {
            for (int64_t i = b; i < e; ++i) {
                bool ok = false;
                Interval r = face_bound(mv, prog, i, opt, &ok);
                proven[i] = ok;
                lo[i] = r.lo;
                hi[i] = r.hi;
            }
        }, 1);
    }
    const size_t F = size_t(mv.num_faces);
    if (with_proven)
        return nb::make_tuple(bind::out(std::move(lo), {F}), bind::out(std::move(hi), {F}),
                              bind::out(std::move(proven), {F}));
    return nb::make_tuple(bind::out(std::move(lo), {F}), bind::out(std::move(hi), {F}));
}

// face_bounds on the named faces only (Scene.edited: the others keep their bounds), with the
// options of the whole mesh, so that each face's bound is bitwise face_bounds's.
nb::tuple face_bounds_of(const SceneData& s, In<int32_t> faces, int threads) {
    const MeshView mv = s.mesh();
    const DispProgram prog = s.program();
    check::heights(mv.num_faces, faces.data(), faces.size(), 3 * faces.size());
    check::threads(threads);
    const size_t n = faces.size();
    const int32_t* ids = faces.data();
    std::vector<double> lo(n), hi(n);
    const disp::RefineOptions opt = face_bound_options(prog, mv.num_faces);
    {
        nb::gil_scoped_release release;
        parallel_for(int64_t(n), threads, [&](int64_t b, int64_t e, int) {
            for (int64_t i = b; i < e; ++i) {
                bool ok = false;
                Interval r = face_bound(mv, prog, ids[i], opt, &ok);
                lo[size_t(i)] = r.lo;
                hi[size_t(i)] = r.hi;
            }
        }, 1);
    }
    return nb::make_tuple(bind::out(std::move(lo), {n}), bind::out(std::move(hi), {n}));
}

nb::ndarray<nb::numpy, double> eval_heights(const SceneData& s, In<int32_t> face_ids,
                                            In<double> bary) {
    const MeshView mv = s.mesh();
    const DispProgram prog = s.program();
    check::heights(mv.num_faces, face_ids.data(), face_ids.size(), bary.size());
    const size_t q = face_ids.size();
    std::vector<double> h(q);
    const int32_t* fi = face_ids.data();
    const double* bb = bary.data();
    {
        nb::gil_scoped_release release;
        for (size_t i = 0; i < q; ++i) {
            TriCtx t = tri_ctx(mv, fi[i]);
            h[i] = eval_height(prog, make_point(t, bb[3 * i], bb[3 * i + 1], bb[3 * i + 2]));
        }
    }
    return bind::out(std::move(h), {q});
}

}  // namespace

NB_MODULE(_displacement, m) {
    m.doc() = "The scene arrays as one C++ object, displacement evaluators and level-N grids.";
    // The largest level the kernels take (checks.hpp), for the Python checks.
    m.attr("MAX_LEVEL") = check::kMaxLevel;

    // How the C++ core was compiled (recorded in every results row).
    m.def("build_info", [] {
        nb::dict d;
        d["compiler"] = DISPBENCH_CXX_COMPILER;
        d["flags"] = DISPBENCH_CXX_FLAGS;
        d["cplusplus"] = long(__cplusplus);
        return d;
    });
    m.def("type_names", [] {
        std::vector<std::string> names;
        for (const auto& t : kTypes) names.emplace_back(t.name);
        return names;
    });

    nb::class_<SceneData>(m, "SceneData", nb::is_weak_referenceable(),
                          "A scene's mesh, uv, bounds and displacement program, copied once from "
                          "the arrays dispbench.datasets compiled (Scene.core) and read by every "
                          "tracer built on the scene without a copy.")
        .def(
            "__init__",
            [](SceneData* self, In<double> v, In<double> n, In<int32_t> f, In<double> uv,
               In<int32_t> kind, In<int32_t> po, In<int32_t> co, In<int32_t> cc, In<int32_t> ch,
               In<double> par, In<double> h_lo, In<double> h_hi) {
                SceneData s;
                for (auto [to, from] : std::initializer_list<Field<double>>{
                         {&s.vertices, &v}, {&s.normals, &n}, {&s.uv, &uv}, {&s.h_lo, &h_lo},
                         {&s.h_hi, &h_hi}, {&s.params, &par}})
                    *to = bind::copy(*from);
                for (auto [to, from] : std::initializer_list<Field<int32_t>>{
                         {&s.faces, &f}, {&s.kind, &kind}, {&s.param_off, &po}, {&s.child_off, &co},
                         {&s.child_count, &cc}, {&s.children, &ch}})
                    *to = bind::copy(*from);
                check::scene(s);
                s.finish();
                new (self) SceneData(std::move(s));
            },
            nb::arg("vertices"), nb::arg("normals"), nb::arg("faces"), nb::arg("uv"),
            nb::arg("kind"), nb::arg("param_off"), nb::arg("child_off"), nb::arg("child_count"),
            nb::arg("children"), nb::arg("params"), nb::arg("h_lo").none() = nb::none(),
            nb::arg("h_hi").none() = nb::none())
        .def("set_bounds", &set_bounds, nb::arg("h_lo"), nb::arg("h_hi"),
             "Set the per-face bounds (once; they must be absent).")
        .def_prop_ro("num_faces", &SceneData::num_faces)
        .def_prop_ro("has_bounds", [](const SceneData& s) { return !s.h_lo.empty(); })
        .def("memory_bytes", &SceneData::memory_bytes);

    // Conservative (h_lo, h_hi) of the displacement over each face.
    m.def("face_bounds", &face_bounds, nb::arg("scene"), nb::arg("threads") = 0,
          nb::arg("with_proven") = false);
    m.def("face_bounds_of", &face_bounds_of, nb::arg("scene"), nb::arg("faces"),
          nb::arg("threads") = 0);
    // Heights at arbitrary barycentrics (face[i], bary[i]) of the continuous surface.
    m.def("eval_heights", &eval_heights, nb::arg("scene"), nb::arg("face_ids"), nb::arg("bary"));
}
