// dispbench.methods.march._march: the fixed-step ray march (march.hpp) bound through the one
// tracer binding (tracer_binding.hpp).
#include "march.hpp"
#include "shell_kernel.hpp"

using namespace dispbench;
namespace nb = nanobind;

namespace {

struct March : bind::ShellKernel {
    MarchParams mp;
    March(const MeshView& m, const DispProgram& p, double step, int refine, bool jitter,
          uint64_t seed)
        : ShellKernel(m, p), mp{step, refine, jitter, seed} {}
    void trace(const Ray& r, int64_t i, int, MarchHit& h, MarchStats& s) const {
        trace_march_ray(sc, mp, r, uint64_t(i), h, s);
    }
};

}  // namespace

NB_MODULE(_march, m) {
    m.doc() = "Fixed-step ray march of displaced triangles inside their shells.";
    bind::tracer<March, double, int, bool, uint64_t>(
        m, "MarchTracer", "The fixed-step march of a SceneData at levels N.",
        {{"steps", &MarchHit::steps}, {"evals", &MarchHit::evals}, {"shells", &MarchHit::shells}},
        {{"capped", &MarchStats::capped}, {"fallbacks", &MarchStats::fallbacks},
         {"unbracketed", &MarchStats::unbracketed}, {"rejected", &MarchStats::rejected}},
        nb::arg("step"), nb::arg("refine"), nb::arg("jitter"), nb::arg("seed"));
}
