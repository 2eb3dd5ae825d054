// dispbench.methods.embree._embree: the level-N micro-surface as an Embree 3 triangle geometry
// (embree_tri.hpp), bound through embree_binding.hpp.
#include "embree_binding.hpp"
#include "embree_tri.hpp"

namespace nb = nanobind;
using namespace dispbench;

NB_MODULE(_embree, m) {
    m.doc() = "Native Embree 3 triangles: the welded level-N micro-surface (method embree).";
    bind::embree_module_defs(m);
    bind::embree_tracer<embree::TriangleKernel, bool, bool, int, bool, int64_t, int>(
        m, "EmbreeTriangleTracer",
        "The level-N micro-surface of a SceneData as one Embree triangle geometry.",
        nb::arg("robust"), nb::arg("compact"), nb::arg("quality"), nb::arg("refine_t"),
        nb::arg("budget_bytes"), nb::arg("build_threads"))
        .def("micro_triangles",
             [](const bind::EmbreeTracer<embree::TriangleKernel>& t) {
                 return t.kernel().micro_triangles();
             })
        .def("micro_vertices", [](const bind::EmbreeTracer<embree::TriangleKernel>& t) {
            return t.kernel().micro_vertices();
        });
}
