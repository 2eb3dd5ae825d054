// dispbench.methods.embreegrid._embreegrid: the level-N micro-surface as Embree 3 grid
// primitives (embree_grid.hpp), bound through embree_binding.hpp.
#include "embree_binding.hpp"
#include "embree_grid.hpp"

namespace nb = nanobind;
using namespace dispbench;

NB_MODULE(_embreegrid, m) {
    m.doc() = "Native Embree 3 grids: the level-N micro-surface (method embreegrid).";
    bind::embree_module_defs(m);
    // The mapping records' sizes, for the Python memory estimate (never retyped there).
    m.attr("GRID_RECORD_BYTES") = sizeof(embree::GridPatch);
    m.attr("OFFSET_BYTES") = sizeof(int64_t);
    using T = bind::EmbreeTracer<embree::GridKernel>;
    bind::embree_tracer<embree::GridKernel, bool, bool, int, bool, int64_t, int>(
        m, "EmbreeGridTracer",
        "The level-N micro-surface of a SceneData as Embree grid primitives.",
        nb::arg("robust"), nb::arg("compact"), nb::arg("quality"), nb::arg("refine_t"),
        nb::arg("budget_bytes"), nb::arg("build_threads"))
        .def("micro_triangles", [](const T& t) { return t.kernel().micro_triangles(); })
        .def("grids", [](const T& t) { return t.kernel().grids(); })
        .def("grid_vertices", [](const T& t) { return t.kernel().grid_vertices(); });
}
