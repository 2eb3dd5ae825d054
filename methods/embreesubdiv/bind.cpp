// dispbench.methods.embreesubdiv._embreesubdiv: the base mesh as an Embree 3 subdivision
// geometry displaced by the project's evaluators (embree_subdiv.hpp), bound through
// embree_binding.hpp.
#include "embree_binding.hpp"
#include "embree_subdiv.hpp"

namespace nb = nanobind;
using namespace dispbench;

NB_MODULE(_embreesubdiv, m) {
    m.doc() = "Native Embree 3 subdivision with displacement (method embreesubdiv).";
    bind::embree_module_defs(m);
    using T = bind::EmbreeTracer<embree::SubdivKernel>;
    bind::embree_tracer<embree::SubdivKernel, bool, bool, int, int64_t, int>(
        m, "EmbreeSubdivTracer",
        "A SceneData's base mesh as an Embree subdivision geometry (PIN_ALL) with its "
        "displacement evaluated in Embree's displacement callback.",
        nb::arg("robust"), nb::arg("compact"), nb::arg("quality"), nb::arg("budget_bytes"),
        nb::arg("build_threads"))
        .def("displaced_points", [](const T& t) { return t.kernel().displaced_points(); });
}
