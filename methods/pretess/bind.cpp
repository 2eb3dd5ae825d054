// dispbench.methods.pretess._pretess: thin binding of the tessellator and of the mapping of
// Embree hits back to base-triangle terms. Embree itself is driven from Python (embreex).
#include <cmath>
#include <limits>

#include "dispbench/parallel.hpp"
#include "dispbench/tessellate.hpp"
#include "tracer_binding.hpp"

namespace nb = nanobind;
using namespace dispbench;
using bind::In;

namespace {

nb::dict tessellate_py(const SceneData& scene, const In<int32_t>& N, int threads) {
    const bind::LeveledScene at(scene, N);
    Tessellation T;
    {
        nb::gil_scoped_release release;
        T = tessellate(at.mesh(), at.program(), threads);
    }
    const size_t nv = size_t(T.num_vertices()), nt = size_t(T.num_triangles());
    const size_t nf = T.face_offset.size();
    nb::dict r;
    r["vertices"] = bind::out(std::move(T.vertices), {nv, 3});
    r["indices"] = bind::out(std::move(T.indices), {nt, 3});
    r["face_offset"] = bind::out(std::move(T.face_offset), {nf});
    return r;
}

// Embree's hits (micro primID) -> Hits arrays, each hit recomputed in double on the micro-
// triangle it names (micro_hit in tessellate.hpp) and kept only if its t lies in the closed
// interval [tmin, tmax]. A hit before tmin (Embree's float32 origin and surface put it at
// t >= 0 from the shifted origin, the double triangle puts it before tmin) is flagged in
// `below` for the caller to retrace from past it.
class HitMapper {
public:
    HitMapper(const SceneData& scene, const In<int32_t>& N, const In<int64_t>& face_offset)
        : at_(scene, N), face_offset_(bind::copy(face_offset)) {
        check::face_offsets(face_offset_.data(), face_offset_.size(), at_.levels().N.data(),
                            at_.levels().N.size());
        mesh_ = at_.mesh();
        prog_ = at_.program();
    }

    // With Embree's own (u, v, Ng, tfar) and the start of each Embree ray (all n long), the
    // hits keep Embree's float32 t = start + tfar instead (refine_t=False); the interval
    // check is the same.
    nb::dict map(In<int32_t> prim_id, In<double> origins, In<double> dirs, In<double> tmin,
                 In<double> tmax, int threads, In<float> u, In<float> v, In<float> ng,
                 In<float> tfar, In<double> start) {
        const int64_t n = int64_t(prim_id.size());
        if (int64_t(origins.size()) != 3 * n || int64_t(dirs.size()) != 3 * n ||
            int64_t(tmin.size()) != n || int64_t(tmax.size()) != n)
            throw std::invalid_argument("map: arrays must all describe the same rays");
        const bool embree_t = tfar.size() != 0;
        if (embree_t && (int64_t(u.size()) != n || int64_t(v.size()) != n ||
                         int64_t(ng.size()) != 3 * n || int64_t(tfar.size()) != n ||
                         int64_t(start.size()) != n))
            throw std::invalid_argument("map: u, v, ng, tfar and start must describe the rays");
        const float *pu = u.data(), *pv = v.data(), *pn = ng.data(), *pt = tfar.data();
        const double* ps = start.data();
        const size_t un = static_cast<size_t>(n);
        bind::HitArrays hits{un};
        std::vector<int32_t> below(un, 0);
        const int32_t* id = prim_id.data();
        const int64_t total = face_offset_.back();
        std::vector<int64_t> degenerate(size_t(resolve_threads(threads)), 0);
        bind::for_each_ray(origins, dirs, tmin, tmax, int(degenerate.size()),
                           [&](int64_t i, const Ray& r, int tid) {
            const V3 zero(0, 0, 0);
            MicroHit h;
            if (id[i] < 0 || id[i] >= total) {
                hits.set(size_t(i), INFINITY, -1, 0.0, 0.0, zero);
                return;
            }
            if (embree_t) {
                micro_to_base(face_offset_.data(), mesh_.num_faces, mesh_.N, id[i], pu[i],
                              pv[i], h.face, h.b, h.c);
                const V3 g(pn[3 * i], pn[3 * i + 1], pn[3 * i + 2]);
                const double len = std::sqrt(dot(g, g));
                h.normal = len > 0 ? (1.0 / len) * g : zero;
                h.t = ps[i] + double(pt[i]) / std::sqrt(dot(r.d, r.d));
            } else if (!micro_hit(mesh_, prog_, face_offset_.data(), r, id[i], h)) {
                ++degenerate[size_t(tid)];
                hits.set(size_t(i), INFINITY, -1, 0.0, 0.0, zero);
                return;
            }
            if (h.t < r.tmin) {
                below[size_t(i)] = 1;
                hits.set(size_t(i), INFINITY, -1, 0.0, 0.0, zero);
            } else if (!(h.t <= r.tmax)) {
                hits.set(size_t(i), INFINITY, -1, 0.0, 0.0, zero);
            } else {
                hits.set(size_t(i), h.t, h.face, h.b, h.c, h.normal);
            }
        });
        int64_t deg = 0;
        for (int64_t d : degenerate) deg += d;
        nb::dict r;
        hits.into(r);
        r["below"] = bind::out(std::move(below), {un});
        r["degenerate"] = deg;
        return r;
    }

    size_t memory_bytes() const {
        return at_.memory_bytes() + face_offset_.size() * sizeof(int64_t);
    }
    const SceneData& scene() const { return at_.scene(); }

private:
    bind::LeveledScene at_;
    std::vector<int64_t> face_offset_;
    MeshView mesh_;
    DispProgram prog_;
};

// Float32 Embree rays for double rays over [t_start, t_max] (embree_ray in tessellate.hpp).
nb::dict embree_rays(In<double> origins, In<double> dirs, In<double> t_start, In<double> t_max,
                     double margin, bool back_off, int threads) {
    const int64_t n = int64_t(t_start.size());
    if (int64_t(origins.size()) != 3 * n || int64_t(dirs.size()) != 3 * n ||
        int64_t(t_max.size()) != n)
        throw std::invalid_argument("embree_rays: arrays must all describe the same rays");
    const size_t un = size_t(n);
    std::vector<float> o32(3 * un), d32(3 * un), tfar(un);
    std::vector<double> start(un);
    const double *o = origins.data(), *d = dirs.data(), *ts = t_start.data(),
                 *tm = t_max.data();
    {
        nb::gil_scoped_release release;
        parallel_for(n, threads, [&](int64_t b, int64_t e, int) {
            for (int64_t i = b; i < e; ++i)
                embree_ray(load3(o + 3 * i), load3(d + 3 * i), ts[i], tm[i], margin, back_off,
                           &o32[size_t(3 * i)], &d32[size_t(3 * i)], tfar[size_t(i)],
                           start[size_t(i)]);
        }, 8192);
    }
    nb::dict r;
    r["origins"] = bind::out(std::move(o32), {un, 3});
    r["directions"] = bind::out(std::move(d32), {un, 3});
    r["tfar"] = bind::out(std::move(tfar), {un});
    r["start"] = bind::out(std::move(start), {un});
    return r;
}

}  // namespace

NB_MODULE(_pretess, m) {
    m.doc() = "Level-N tessellation of displaced meshes and Embree hit mapping (pretess).";
    m.def("tessellate", &tessellate_py, nb::arg("scene"), nb::arg("N"), nb::arg("threads") = 0,
          "Welded level-N micro-surface of a SceneData: float32 vertices (nv,3), int32 indices "
          "(nt,3), and int64 face_offset (F+1,) (face f owns micro-triangles "
          "face_offset[f]..[f+1]).");
    m.def("embree_rays", &embree_rays, nb::arg("origins"), nb::arg("directions"),
          nb::arg("t_start"), nb::arg("t_max"), nb::arg("margin"), nb::arg("back_off"),
          nb::arg("threads") = 0,
          "float32 origins, directions and tfar of Embree rays over [t_start, t_max], "
          "reaching a margin past t_max (and before t_start with back_off).");
    nb::class_<HitMapper>(m, "HitMapper")
        .def(nb::init<const SceneData&, const In<int32_t>&, const In<int64_t>&>(),
             nb::arg("scene"), nb::arg("N"), nb::arg("face_offset"), nb::keep_alive<1, 2>())
        .def("map", &HitMapper::map, nb::arg("prim_id"), nb::arg("origins"),
             nb::arg("directions"), nb::arg("tmin"), nb::arg("tmax"), nb::arg("threads"),
             nb::arg("u"), nb::arg("v"), nb::arg("ng"), nb::arg("tfar"), nb::arg("start"),
             "Embree micro primIDs -> dict t, prim, bary (b, c), normal (double, on the named "
             "micro-triangle; hits outside [tmin, tmax] dropped), below (int32: hit before "
             "tmin) and degenerate (count).")
        .def("memory_bytes", &HitMapper::memory_bytes)
        .def_prop_ro("scene", &HitMapper::scene, nb::rv_policy::reference);
}
