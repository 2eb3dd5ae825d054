// dispbench.methods.hier._hier: thin binding of the hierarchical traversal (hier.hpp).
#include <nanobind/stl/string.h>

#include <stdexcept>
#include <string>

#include "../core/src/bind_util.hpp"
#include "dispbench/hier.hpp"
#include "dispbench/parallel.hpp"

namespace nb = nanobind;
using namespace dispbench;
using bind::In;

namespace {

class HierTracer {
public:
    HierTracer(SceneData data, int leaf, double max_bytes_per_tri, int threads)
        : data_(std::move(data)) {
        sc_.mesh = data_.mesh();
        sc_.prog = data_.program();
        int64_t bad = -1;
        if (!sc_.plan(leaf, max_bytes_per_tri, bad))
            throw std::invalid_argument(
                "budget: too small for face " + std::to_string(bad) + " at N = " +
                std::to_string(data_.N[size_t(bad)]) + ": its leaves would exceed " +
                std::to_string(kHierMaxLeaf) + " cells a side");
        nb::gil_scoped_release release;
        sc_.build(resolve_threads(threads));
    }

    nb::dict trace(In<double> origins, In<double> dirs, In<double> tmin, In<double> tmax,
                   int threads) {
        const int64_t n = int64_t(tmin.size());
        bind::HitArrays hits{size_t(n)};
        std::vector<int32_t> cells(n), nodes(n), subs(n), leaves(n), faces(n);
        const int nt = resolve_threads(threads);
        std::vector<HierStats> stats(nt);
        bind::for_each_ray(origins, dirs, tmin, tmax, nt, [&](int64_t i, const Ray& r, int tid) {
            HierHit h;
            trace_hier_ray(sc_, r, h, stats[tid]);
            hits.set(size_t(i), h.t, h.prim, h.b, h.c, h.normal);
            cells[i] = h.cells;
            nodes[i] = h.nodes;
            subs[i] = h.subs;
            leaves[i] = h.leaves;
            faces[i] = h.faces;
        });
        HierStats total;
        for (const auto& s : stats) total.overruns += s.overruns;
        const size_t N = size_t(n);
        nb::dict r;
        hits.into(r);
        r["cells"] = bind::out(std::move(cells), {N});
        r["nodes"] = bind::out(std::move(nodes), {N});
        r["subs"] = bind::out(std::move(subs), {N});
        r["leaves"] = bind::out(std::move(leaves), {N});
        r["faces"] = bind::out(std::move(faces), {N});
        r["overruns"] = total.overruns;
        return r;
    }

    size_t memory_bytes() const { return data_.memory_bytes() + sc_.memory_bytes(); }
    size_t node_bytes() const { return sc_.node_bytes(); }
    // Per face: levels below the root (K) and leaf side in cells (L).
    nb::dict layout() const {
        std::vector<int32_t> K, L;
        for (const auto& f : sc_.faces) K.push_back(f.K), L.push_back(f.L);
        const size_t F = K.size();
        nb::dict r;
        r["K"] = bind::out(std::move(K), {F});
        r["L"] = bind::out(std::move(L), {F});
        return r;
    }

private:
    SceneData data_;
    HierScene sc_;
};

}  // namespace

NB_MODULE(_hier, m) {
    m.doc() = "Hierarchical traversal of the level-N micro-surface: a quadtree over each face.";
    nb::class_<HierTracer>(m, "HierTracer")
        .def(
            "__init__",
            [](HierTracer* self, In<double> v, In<double> n, In<int32_t> f, In<double> uv,
               In<double> lo, In<double> hi, In<int32_t> N, In<int32_t> kind, In<int32_t> po,
               In<int32_t> co, In<int32_t> cc, In<int32_t> ch, In<double> par, int leaf,
               double max_bytes_per_tri, int threads) {
                new (self) HierTracer(bind::scene_data(v, n, f, uv, lo, hi, N, kind, po, co, cc,
                                                       ch, par),
                                      leaf, max_bytes_per_tri, threads);
            },
            DISPBENCH_SCENE_ARGS, nb::arg("leaf"), nb::arg("max_bytes_per_tri"),
            nb::arg("threads") = 0)
        .def("trace", &HierTracer::trace, nb::arg("origins"), nb::arg("directions"),
             nb::arg("tmin"), nb::arg("tmax"), nb::arg("threads") = 0)
        .def("memory_bytes", &HierTracer::memory_bytes)
        .def("node_bytes", &HierTracer::node_bytes)
        .def("layout", &HierTracer::layout);
}
