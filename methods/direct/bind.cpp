// dispbench.methods.direct._direct: thin binding of the direct column traversal.
#include <nanobind/stl/string.h>

#include "../core/src/bind_util.hpp"
#include "dispbench/direct.hpp"
#include "dispbench/parallel.hpp"

namespace nb = nanobind;
using namespace dispbench;
using bind::In;

namespace {

class DirectTracer {
public:
    DirectTracer(SceneData data, bool walk) : data_(std::move(data)) {
        check::scene(data_, true);
        sc_.mesh = data_.mesh();
        sc_.prog = data_.program();
        sc_.walk = walk;
        nb::gil_scoped_release release;
        sc_.build();
    }

    nb::dict trace(In<double> origins, In<double> dirs, In<double> tmin, In<double> tmax,
                   int threads) {
        const int64_t n = int64_t(tmin.size());
        bind::HitArrays hits{size_t(n)};
        std::vector<int32_t> cells(n), shells(n), nodes(n);
        const int nt = resolve_threads(threads);
        std::vector<DirectStats> stats(nt);
        bind::for_each_ray(origins, dirs, tmin, tmax, nt, [&](int64_t i, const Ray& r, int tid) {
            DirectHit h;
            trace_direct_ray(sc_, r, h, stats[tid]);
            hits.set(size_t(i), h.t, h.prim, h.b, h.c, h.normal);
            cells[i] = h.cells;
            shells[i] = h.shells;
            nodes[i] = h.nodes;
        });
        DirectStats total;
        for (const auto& s : stats) {
            total.overruns += s.overruns;
            total.locate_fallbacks += s.locate_fallbacks;
            total.segment_scans += s.segment_scans;
            total.exact_faces += s.exact_faces;
        }
        const size_t N = size_t(n);
        nb::dict r;
        hits.into(r);
        r["cells"] = bind::out(std::move(cells), {N});
        r["shells"] = bind::out(std::move(shells), {N});
        r["nodes"] = bind::out(std::move(nodes), {N});
        r["overruns"] = total.overruns;
        r["locate_fallbacks"] = total.locate_fallbacks;
        r["segment_scans"] = total.segment_scans;
        r["exact_faces"] = total.exact_faces;
        return r;
    }

    size_t memory_bytes() const { return data_.memory_bytes() + sc_.memory_bytes(); }

private:
    SceneData data_;
    ShellScene sc_;
};

}  // namespace

NB_MODULE(_direct, m) {
    m.doc() = "Direct column traversal of displaced triangles (Smits, Shirley, Stark 2000).";
    nb::class_<DirectTracer>(m, "DirectTracer")
        .def(
            "__init__",
            [](DirectTracer* self, In<double> v, In<double> n, In<int32_t> f, In<double> uv,
               In<double> lo, In<double> hi, In<int32_t> N, In<int32_t> kind, In<int32_t> po,
               In<int32_t> co, In<int32_t> cc, In<int32_t> ch, In<double> par, bool walk) {
                new (self) DirectTracer(bind::scene_data(v, n, f, uv, lo, hi, N, kind, po, co, cc,
                                                         ch, par), walk);
            },
            DISPBENCH_SCENE_ARGS, nb::arg("walk") = true)
        .def("trace", &DirectTracer::trace, nb::arg("origins"), nb::arg("directions"),
             nb::arg("tmin"), nb::arg("tmax"), nb::arg("threads") = 0)
        .def("memory_bytes", &DirectTracer::memory_bytes);
}
