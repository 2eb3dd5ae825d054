// dispbench.methods.pretess._pretess: thin binding of the tessellator and of the mapping of
// Embree hits back to base-triangle terms. Embree itself is driven from Python (embreex).
#include <cmath>
#include <limits>

#include "../core/src/bind_util.hpp"
#include "dispbench/parallel.hpp"
#include "dispbench/tessellate.hpp"

namespace nb = nanobind;
using namespace dispbench;
using bind::In;

namespace {

nb::dict tessellate_py(const SceneData& data, int threads) {
    check::scene(data, true);
    Tessellation T;
    {
        nb::gil_scoped_release release;
        T = tessellate(data.mesh(), data.program(), threads);
    }
    const size_t nv = size_t(T.num_vertices()), nt = size_t(T.num_triangles());
    const size_t nf = T.face_offset.size();
    nb::dict r;
    r["vertices"] = bind::out(std::move(T.vertices), {nv, 3});
    r["indices"] = bind::out(std::move(T.indices), {nt, 3});
    r["face_offset"] = bind::out(std::move(T.face_offset), {nf});
    return r;
}

// Embree's (primID, u, v, Ng, tfar) -> Hits arrays; t is shifted back by the origin offset t0.
nb::dict map_hits(In<int64_t> face_offset, In<int32_t> levels, In<int32_t> prim_id,
                  In<float> u, In<float> v, In<float> ng, In<float> tfar, In<double> t0,
                  int threads) {
    const int64_t n = int64_t(prim_id.size());
    const int64_t F = int64_t(levels.size());
    check::face_offsets(face_offset.data(), face_offset.size(), levels.data(), size_t(F));
    if (int64_t(u.size()) != n || int64_t(v.size()) != n || int64_t(tfar.size()) != n ||
        int64_t(t0.size()) != n || int64_t(ng.size()) != 3 * n)
        throw std::invalid_argument("map_hits: arrays must all describe the same rays");
    const size_t un = static_cast<size_t>(n);
    bind::HitArrays hits{un};
    const int64_t* fo = face_offset.data();
    const int32_t* lv = levels.data();
    const int32_t* id = prim_id.data();
    const float *pu = u.data(), *pv = v.data(), *pn = ng.data(), *pt = tfar.data();
    const double* p0 = t0.data();
    const int64_t total = fo[F];
    {
        nb::gil_scoped_release release;
        parallel_for(n, threads, [&](int64_t b, int64_t e, int) {
            for (int64_t i = b; i < e; ++i) {
                if (id[i] < 0 || id[i] >= total) {
                    hits.set(size_t(i), std::numeric_limits<double>::infinity(), -1, 0.0, 0.0,
                             V3(0, 0, 0));
                    continue;
                }
                int32_t face;
                double bb, bc;
                micro_to_base(fo, F, lv, id[i], pu[i], pv[i], face, bb, bc);
                // Embree's Ng is (v1 - v0) x (v2 - v0), unnormalised: the cell's winding.
                const V3 g(pn[3 * i], pn[3 * i + 1], pn[3 * i + 2]);
                const double len = std::sqrt(dot(g, g));
                hits.set(size_t(i), p0[i] + double(pt[i]), face, bb, bc,
                         len > 0 ? (1.0 / len) * g : V3(0, 0, 0));
            }
        }, 4096);
    }
    nb::dict r;
    hits.into(r);
    return r;
}

}  // namespace

NB_MODULE(_pretess, m) {
    m.doc() = "Level-N tessellation of displaced meshes and Embree hit mapping (pretess).";
    m.def(
        "tessellate",
        [](In<double> v, In<double> n, In<int32_t> f, In<double> uv, In<double> lo,
           In<double> hi, In<int32_t> N, In<int32_t> kind, In<int32_t> po, In<int32_t> co,
           In<int32_t> cc, In<int32_t> ch, In<double> par, int threads) {
            return tessellate_py(
                bind::scene_data(v, n, f, uv, lo, hi, N, kind, po, co, cc, ch, par), threads);
        },
        DISPBENCH_SCENE_ARGS, nb::arg("threads") = 0,
        "Welded level-N micro-surface: float32 vertices (nv,3), int32 indices (nt,3), and "
        "int64 face_offset (F+1,) (face f owns micro-triangles face_offset[f]..[f+1]).");
    m.def("map_hits", &map_hits, nb::arg("face_offset"), nb::arg("levels"), nb::arg("prim_id"),
          nb::arg("u"), nb::arg("v"), nb::arg("ng"), nb::arg("tfar"), nb::arg("t0"),
          nb::arg("threads") = 0,
          "Embree hits (micro primID, u, v, Ng, tfar) -> dict t, prim, bary (b, c), normal.");
}
