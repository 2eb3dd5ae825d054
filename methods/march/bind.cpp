// dispbench.methods.march._march: thin binding of the fixed-step ray march.
#include <nanobind/stl/string.h>

#include "../core/src/bind_util.hpp"
#include "dispbench/march.hpp"
#include "dispbench/parallel.hpp"

namespace nb = nanobind;
using namespace dispbench;
using bind::In;

namespace {

class MarchTracer {
public:
    MarchTracer(SceneData data, MarchParams mp) : data_(std::move(data)), mp_(mp) {
        check::scene(data_, true);
        sc_.mesh = data_.mesh();
        sc_.prog = data_.program();
        nb::gil_scoped_release release;
        sc_.build();
    }

    nb::dict trace(In<double> origins, In<double> dirs, In<double> tmin, In<double> tmax,
                   int threads) {
        const int64_t n = int64_t(tmin.size());
        bind::HitArrays hits{size_t(n)};
        std::vector<int32_t> steps(n), evals(n), shells(n);
        const int nt = resolve_threads(threads);
        std::vector<MarchStats> stats(nt);
        bind::for_each_ray(origins, dirs, tmin, tmax, nt, [&](int64_t i, const Ray& r, int tid) {
            MarchHit h;
            trace_march_ray(sc_, mp_, r, uint64_t(i), h, stats[tid]);
            hits.set(size_t(i), h.t, h.prim, h.b, h.c, h.normal);
            steps[i] = h.steps;
            evals[i] = h.evals;
            shells[i] = h.shells;
        });
        MarchStats total;
        for (const auto& s : stats) {
            total.capped += s.capped;
            total.fallbacks += s.fallbacks;
            total.unbracketed += s.unbracketed;
            total.rejected += s.rejected;
        }
        const size_t N = size_t(n);
        nb::dict r;
        hits.into(r);
        r["steps"] = bind::out(std::move(steps), {N});
        r["evals"] = bind::out(std::move(evals), {N});
        r["shells"] = bind::out(std::move(shells), {N});
        r["capped"] = total.capped;
        r["fallbacks"] = total.fallbacks;
        r["unbracketed"] = total.unbracketed;
        r["rejected"] = total.rejected;
        return r;
    }

    size_t memory_bytes() const { return data_.memory_bytes() + sc_.memory_bytes(); }

private:
    SceneData data_;
    ShellScene sc_;
    MarchParams mp_;
};

}  // namespace

NB_MODULE(_march, m) {
    m.doc() = "Fixed-step ray march of displaced triangles inside their shells.";
    nb::class_<MarchTracer>(m, "MarchTracer")
        .def(
            "__init__",
            [](MarchTracer* self, In<double> v, In<double> n, In<int32_t> f, In<double> uv,
               In<double> lo, In<double> hi, In<int32_t> N, In<int32_t> kind, In<int32_t> po,
               In<int32_t> co, In<int32_t> cc, In<int32_t> ch, In<double> par, double step,
               int refine, bool jitter, uint64_t seed) {
                MarchParams mp;
                mp.step = step;
                mp.refine = refine;
                mp.jitter = jitter;
                mp.seed = seed;
                new (self) MarchTracer(
                    bind::scene_data(v, n, f, uv, lo, hi, N, kind, po, co, cc, ch, par), mp);
            },
            DISPBENCH_SCENE_ARGS, nb::arg("step"), nb::arg("refine"), nb::arg("jitter"),
            nb::arg("seed"))
        .def("trace", &MarchTracer::trace, nb::arg("origins"), nb::arg("directions"),
             nb::arg("tmin"), nb::arg("tmax"), nb::arg("threads") = 0)
        .def("memory_bytes", &MarchTracer::memory_bytes);
}
