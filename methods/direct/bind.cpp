// dispbench.methods.direct._direct: the direct column traversal (direct.hpp) bound through
// the one tracer binding (tracer_binding.hpp).
#include "direct.hpp"
#include "shell_kernel.hpp"

using namespace dispbench;
namespace nb = nanobind;

namespace {

struct Direct : bind::ShellKernel {
    Direct(const MeshView& m, const DispProgram& p, bool walk) : ShellKernel(m, p, walk) {}
    void trace(const Ray& r, int64_t, int, DirectHit& h, DirectStats& s) const {
        trace_direct_ray(sc, r, h, s);
    }
};

}  // namespace

NB_MODULE(_direct, m) {
    m.doc() = "Direct column traversal of displaced triangles (Smits, Shirley, Stark 2000).";
    bind::tracer<Direct, bool>(
        m, "DirectTracer", "The direct traversal of a SceneData at levels N.",
        {{"cells", &DirectHit::cells}, {"shells", &DirectHit::shells}, {"nodes", &DirectHit::nodes}},
        {{"overruns", &DirectStats::overruns}, {"locate_fallbacks", &DirectStats::locate_fallbacks},
         {"segment_scans", &DirectStats::segment_scans}, {"exact_faces", &DirectStats::exact_faces}},
        nb::arg("walk") = true);
}
