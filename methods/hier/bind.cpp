// dispbench.methods.hier._hier: the hierarchical traversal (hier.hpp) bound through the one
// tracer binding (tracer_binding.hpp), with its node bytes and per-face layout.
#include <stdexcept>
#include <string>

#include "dispbench/hier.hpp"
#include "tracer_binding.hpp"

using namespace dispbench;
namespace nb = nanobind;

namespace {

struct Hier : bind::Kernel {
    HierScene sc;
    Hier(const MeshView& m, const DispProgram& p, int leaf, double max_bytes_per_tri, int threads) {
        sc.mesh = m;
        sc.prog = p;
        int64_t bad = -1;
        if (!sc.plan(leaf, max_bytes_per_tri, bad))
            throw std::invalid_argument(
                "budget: too small for face " + std::to_string(bad) + " at N = " +
                std::to_string(m.N[bad]) + ": its leaves would exceed " +
                std::to_string(kHierMaxLeaf) + " cells a side");
        sc.build(resolve_threads(threads));
    }
    void trace(const Ray& r, int64_t, int, HierHit& h, HierStats& s) const {
        trace_hier_ray(sc, r, h, s);
    }
    size_t memory_bytes() const { return sc.memory_bytes(); }
    // Per face: levels below the root (K) and leaf side in cells (L).
    nb::dict layout() const {
        std::vector<int32_t> K, L;
        for (const auto& f : sc.faces) K.push_back(f.K), L.push_back(f.L);
        nb::dict r;
        r["K"] = bind::out(std::move(K), {sc.faces.size()});
        r["L"] = bind::out(std::move(L), {sc.faces.size()});
        return r;
    }
};

}  // namespace

NB_MODULE(_hier, m) {
    m.doc() = "Hierarchical traversal of the level-N micro-surface: a quadtree over each face.";
    bind::tracer<Hier, int, double, int>(
        m, "HierTracer", "The quadtree traversal of a SceneData at levels N.",
        {{"cells", &HierHit::cells}, {"nodes", &HierHit::nodes}, {"subs", &HierHit::subs},
         {"leaves", &HierHit::leaves}, {"faces", &HierHit::faces}},
        {{"overruns", &HierStats::overruns}}, nb::arg("leaf"), nb::arg("max_bytes_per_tri"),
        nb::arg("threads") = 0)
        .def("node_bytes", [](const bind::Tracer<Hier>& t) { return t.kernel().sc.node_bytes(); })
        .def("layout", [](const bind::Tracer<Hier>& t) { return t.kernel().layout(); });
}
