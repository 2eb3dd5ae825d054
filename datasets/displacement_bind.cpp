// dispbench.datasets._displacement: the C++ displacement evaluators (methods/core/include),
// bound here for scene preparation: per-face bounds and height checks. Lives with the data
// because bounds and validation are part of a scene, and datasets/ imports no method.
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "../methods/core/src/bind_util.hpp"
#include "dispbench/grid.hpp"
#include "dispbench/parallel.hpp"

namespace nb = nanobind;
using namespace dispbench;
using bind::In;

namespace {

SceneData args(const In<double>& v, const In<double>& n, const In<int32_t>& f, const In<double>& uv,
               const In<int32_t>& kind, const In<int32_t>& po, const In<int32_t>& co,
               const In<int32_t>& cc, const In<int32_t>& ch, const In<double>& par) {
    In<double> empty;
    In<int32_t> iempty;
    return bind::scene_data(v, n, f, uv, empty, empty, iempty, kind, po, co, cc, ch, par);
}

}  // namespace

NB_MODULE(_displacement, m) {
    m.doc() = "Displacement evaluators and level-N grids shared by every method.";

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

    // Conservative (h_lo, h_hi) of the displacement over each face.
    m.def(
        "face_bounds",
        [](In<double> v, In<double> n, In<int32_t> f, In<double> uv, In<int32_t> kind,
           In<int32_t> po, In<int32_t> co, In<int32_t> cc, In<int32_t> ch, In<double> par,
           int threads, bool with_proven) {
            SceneData s = args(v, n, f, uv, kind, po, co, cc, ch, par);
            MeshView mv = s.mesh();
            DispProgram prog = s.program();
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
            size_t F = size_t(mv.num_faces);
            if (with_proven)
                return nb::make_tuple(bind::out(std::move(lo), {F}), bind::out(std::move(hi), {F}),
                                      bind::out(std::move(proven), {F}));
            return nb::make_tuple(bind::out(std::move(lo), {F}), bind::out(std::move(hi), {F}));
        },
        nb::arg("vertices"), nb::arg("normals"), nb::arg("faces"), nb::arg("uv"), nb::arg("kind"),
        nb::arg("param_off"), nb::arg("child_off"), nb::arg("child_count"), nb::arg("children"),
        nb::arg("params"), nb::arg("threads") = 0, nb::arg("with_proven") = false);

    // Heights at arbitrary barycentrics (face[i], bary[i]) of the continuous surface.
    m.def(
        "eval_heights",
        [](In<double> v, In<double> n, In<int32_t> f, In<double> uv, In<int32_t> kind,
           In<int32_t> po, In<int32_t> co, In<int32_t> cc, In<int32_t> ch, In<double> par,
           In<int32_t> face_ids, In<double> bary) {
            SceneData s = args(v, n, f, uv, kind, po, co, cc, ch, par);
            MeshView mv = s.mesh();
            DispProgram prog = s.program();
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
        },
        nb::arg("vertices"), nb::arg("normals"), nb::arg("faces"), nb::arg("uv"), nb::arg("kind"),
        nb::arg("param_off"), nb::arg("child_off"), nb::arg("child_count"), nb::arg("children"),
        nb::arg("params"), nb::arg("face_ids"), nb::arg("bary"));
}
