// The kernel of the tracers over hier.hpp (hier, hierstore): the HierScene planned and built
// once, with its node bytes and per-face layout (tracer_binding.hpp binds it).
#pragma once
#include <stdexcept>
#include <string>

#include "hier.hpp"
#include "tracer_binding.hpp"

namespace dispbench::bind {

struct HierKernel : Kernel {
    HierScene sc;
    HierKernel(const MeshView& m, const DispProgram& p, const Cancel& cancel, int leaf,
               double max_bytes_per_tri, int threads, bool store_heights) {
        sc.mesh = m;
        sc.prog = p;
        sc.store_heights = store_heights;
        int64_t bad = -1;
        if (!sc.plan(leaf, max_bytes_per_tri, bad, &cancel))
            throw std::invalid_argument(
                "budget: too small for face " + std::to_string(bad) + " at N = " +
                std::to_string(m.N[bad]) + ": its leaves would exceed " +
                std::to_string(kHierMaxLeaf) + " cells a side");
        sc.build(resolve_threads(threads), &cancel);
    }
    void trace(const Ray& r, int64_t, int, HierHit& h, HierStats& s) const {
        trace_hier_ray(sc, r, h, s);
    }
    size_t memory_bytes() const { return sc.memory_bytes(); }
    // Method.update: the named faces' trees rebuilt in place (HierScene::rebuild).
    void update(const MeshView& m, const DispProgram& p, const int32_t* ids, int64_t n,
                int threads) {
        sc.mesh = m;
        sc.prog = p;
        sc.rebuild(ids, n, threads);
    }
    // Per face: levels below the root (K) and leaf side in cells (L).
    nanobind::dict layout() const {
        std::vector<int32_t> K, L;
        for (const auto& f : sc.faces) K.push_back(f.K), L.push_back(f.L);
        nanobind::dict r;
        r["K"] = out(std::move(K), {sc.faces.size()});
        r["L"] = out(std::move(L), {sc.faces.size()});
        return r;
    }
};

// Binds a HierKernel subclass K (its constructor takes cancel, leaf, max_bytes_per_tri,
// threads) as `name` in module m, with hier's counters, stats, node_bytes, height_bytes and
// layout; and the module's MAX_LEAF (kHierMaxLeaf) and plan_bytes(N, leaf,
// max_bytes_per_tri, threads): hier_plan_bytes at levels N (store_heights: K's), for the
// memory guard before a tracer is built.
template <class K>
void hier_tracer(nanobind::module_& m, const char* name, const char* doc, bool store_heights) {
    namespace nb = nanobind;
    m.attr("MAX_LEAF") = kHierMaxLeaf;
    // The stored grid's record sizes (HierScene::height_bytes), for hierstore's estimate.
    m.attr("HEIGHT_BYTES") = sizeof(double);
    m.attr("EDGE_POINT_BYTES") = sizeof(V3);
    m.attr("OFFSET_BYTES") = 2 * sizeof(int64_t);
    m.def(
        "plan_bytes",
        [store_heights](const In<int32_t>& N, int leaf, double max_bytes_per_tri, int threads) {
            check::threads(threads);
            if (leaf < 1 || leaf > kHierMaxLeaf)
                throw std::invalid_argument("leaf: must be in [1, " + std::to_string(kHierMaxLeaf) + "]");
            const int64_t F = N.is_valid() ? int64_t(N.size()) : 0;
            check::levels(N.data(), size_t(F), F);
            MeshView mv;
            mv.N = N.data();
            mv.num_faces = F;
            const HierPlanBytes b = hier_plan_bytes(mv, leaf, max_bytes_per_tri, store_heights, threads);
            nb::dict r;
            r["stored"] = b.stored;
            r["build"] = b.build;
            r["bad_face"] = b.bad_face;
            return r;
        },
        nb::arg("N"), nb::arg("leaf"), nb::arg("max_bytes_per_tri"), nb::arg("threads"),
        "Bytes a tracer at levels N would hold (stored) and add while building (build); "
        "bad_face >= 0 where the plan fails (a leaf wider than MAX_LEAF).");
    tracer<K, int, double, int>(
        m, name, doc,
        {{"cells", &HierHit::cells}, {"nodes", &HierHit::nodes}, {"subs", &HierHit::subs},
         {"leaves", &HierHit::leaves}, {"faces", &HierHit::faces}},
        {{"overruns", &HierStats::overruns}}, nb::arg("leaf"), nb::arg("max_bytes_per_tri"),
        nb::arg("threads") = 0)
        .def("node_bytes", [](const Tracer<K>& t) { return t.kernel().sc.node_bytes(); })
        .def("height_bytes", [](const Tracer<K>& t) { return t.kernel().sc.height_bytes(); })
        .def("layout", [](const Tracer<K>& t) { return t.kernel().layout(); });
}

}  // namespace dispbench::bind
