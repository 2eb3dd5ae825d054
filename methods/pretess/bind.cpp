// dispbench.methods.pretess._pretess: thin binding of the tessellator, of pretess's float32
// frame and Embree rays, of the decode of Embree hits to base-triangle terms and of the
// optional double refinement (the algorithms are in tessellate.hpp). Embree itself is driven
// from Python (embreex, which releases the GIL).
#include <atomic>
#include <cmath>
#include <limits>
#include <string>

#include "dispbench/parallel.hpp"
#include "dispbench/tessellate.hpp"
#include "tracer_binding.hpp"

namespace nb = nanobind;
using namespace dispbench;
using bind::In;

namespace {

template <class T>
using Out = nb::ndarray<T, nb::c_contig, nb::device::cpu>;

// The welded micro-surface as float32 world coordinates (db.tessellate, the leak benchmark).
nb::dict tessellate_py(const SceneData& scene, const In<int32_t>& N, int threads) {
    const bind::LeveledScene at(scene, N);
    Tessellation T;
    std::vector<float> v32;
    {
        nb::gil_scoped_release release;
        T = tessellate(at.mesh(), at.program(), threads);
        v32.resize(T.points.size());
        for (size_t i = 0; i < v32.size(); ++i) v32[i] = float(T.points[i]);
        std::vector<double>().swap(T.points);
    }
    const size_t nv = v32.size() / 3, nt = size_t(T.num_triangles());
    const size_t nf = T.face_offset.size();
    nb::dict r;
    r["vertices"] = bind::out(std::move(v32), {nv, 3});
    r["indices"] = bind::out(std::move(T.indices), {nt, 3});
    r["face_offset"] = bind::out(std::move(T.face_offset), {nf});
    return r;
}

void need(const char* what, size_t got, size_t want) {
    if (got != want)
        throw std::invalid_argument(std::string("pretess: ") + what + " has " +
                                    std::to_string(got) + " values, expected " +
                                    std::to_string(want));
}

// pretess's prepared state beside Embree's scene: the frame, the micro-triangle numbering
// (face_offset, levels), and, with `keep_points`, the double points and vertex layout that
// the refinement reads.
class Core {
public:
    Core(const SceneData& scene, const In<int32_t>& N, bool keep_points, int threads)
        : at_(scene, N) {
        mesh_ = at_.mesh();
        nb::gil_scoped_release release;
        layout_ = detail::layout(mesh_);
        Tessellation T = tessellate(mesh_, at_.program(), threads, layout_);
        frame_ = frame_of(T);
        image_ = frame_image(T, frame_);
        int64_t first = -1;
        const int64_t merged = merged_triangles(T, image_, first);
        if (merged > 0) {
            const int64_t f = face_of_micro(T.face_offset.data(), mesh_.num_faces, 0, first);
            throw std::invalid_argument(
                "pretess: the scene's float32 image (centred, half-extent " +
                std::to_string(0.5 * frame_.scale) + " to " + std::to_string(frame_.scale) +
                ") merges corners of " + std::to_string(merged) +
                " micro-triangles (first on face " + std::to_string(f) +
                "): the scene spans more float32 ulps of its size than pretess resolves; use "
                "method 'direct' (double)");
        }
        indices_ = std::move(T.indices);
        face_offset_ = std::move(T.face_offset);
        num_vertices_ = T.num_vertices();
        num_triangles_ = int64_t(indices_.size() / 3);
        if (keep_points) points_ = std::move(T.points);
        levels_ = at_.levels().N;
        uniform_N_ = levels_.empty() ? 0 : levels_[0];
        for (int32_t n : levels_)
            if (n != uniform_N_) uniform_N_ = 0;
        if (!keep_points) layout_ = detail::Layout{};
        index_ = MicroIndex(face_offset_.data(), mesh_.num_faces, levels_.data(), uniform_N_);
    }

    // The float32 image (frame coordinates) and the indices, handed over once for Embree's
    // copy (the Core keeps neither).
    nb::dict take_mesh() {
        if (taken_) throw std::runtime_error("pretess: the mesh was already taken");
        taken_ = true;
        nb::dict r;
        const size_t nv = image_.size() / 3, nt = indices_.size() / 3;
        r["vertices"] = bind::out(std::move(image_), {nv, 3});
        r["indices"] = bind::out(std::move(indices_), {nt, 3});
        return r;
    }

    // float32 Embree rays (embree_ray in tessellate.hpp) for the double rays over
    // [t_start, t_max]; writes o32 (n, 3), d32 (n, 3), tfar (n,) and start (n,).
    void rays(const In<double>& origins, const In<double>& dirs, const In<double>& t_start,
              const In<double>& t_max, double margin, bool back_off, int threads,
              Out<float> o32, Out<float> d32, Out<float> tfar, Out<double> start,
              Out<double> t_scale) const {
        const size_t n = t_start.size();
        need("origins", origins.size(), 3 * n);
        need("directions", dirs.size(), 3 * n);
        need("t_max", t_max.size(), n);
        need("o32", o32.size(), 3 * n);
        need("d32", d32.size(), 3 * n);
        need("tfar", tfar.size(), n);
        need("start", start.size(), n);
        need("t_scale", t_scale.size(), n);
        const double *o = origins.data(), *d = dirs.data(), *ts = t_start.data(),
                     *tm = t_max.data();
        float *po = o32.data(), *pd = d32.data(), *pt = tfar.data();
        double *ps = start.data(), *pk = t_scale.data();
        std::atomic<int64_t> bad{-1};
        std::atomic<int> why{0};
        {
            nb::gil_scoped_release release;
            parallel_for(int64_t(n), threads, [&](int64_t b, int64_t e, int) {
                int64_t bad_i = -1;
                int why_i = 0;
                embree_rays(frame_, o, d, ts, tm, margin, back_off, po, pd, pt, ps, pk, b, e,
                            bad_i, why_i);
                if (bad_i >= 0) {
                    why.store(why_i);
                    bad.store(bad_i);
                }
            }, 8192);
        }
        if (bad.load() >= 0) {
            const int64_t i = bad.load();
            const double* di = d + 3 * i;
            const double dmax = std::max({std::fabs(di[0]), std::fabs(di[1]), std::fabs(di[2])});
            if (why.load() == kRayDirection)
                throw std::invalid_argument(
                    "directions: pretess needs |d|_inf in double's normal range (2^-1021 .. "
                    "2^1023), ray " + std::to_string(i) + " has " + std::to_string(dmax));
            throw std::invalid_argument(
                "origins: ray " + std::to_string(i) + " meets the scene at t ~ " +
                std::to_string(ps[i]) + " (|t| |d|_inf = " +
                std::to_string(std::fabs(ps[i]) * dmax) + ", more than 2^34 times the scene's "
                "frame scale " + std::to_string(frame_.scale) + "): a double t there resolves "
                "less than 2^-18 of the scene's size, coarser than pretess reports; give the "
                "ray an origin nearer the scene");
        }
    }

    // Embree's hits of rays begin .. begin + m (one embreex call: primID, u, v, Ng, tfar, and
    // the chunk's start and t_scale from `rays`, all m long) in base terms (decode_hit), kept
    // only inside the closed [tmin, tmax]; a hit before tmin is flagged in `below` for the
    // caller to retrace. Writes rows begin .. begin + m of t, prim, bary, normal, micro
    // (Embree's primID, -1 for none) and below. Without `check` every hit Embree returned is
    // kept for the refinement, which checks the interval on its double t (Embree's float t may
    // lie a rounding past a t_max that the double t meets exactly). One thread (the caller's
    // Python thread), the GIL released, nothing allocated.
    void decode(int64_t begin, const In<int32_t>& prim_id, const In<float>& u,
                const In<float>& v, const In<float>& ng, const In<float>& tfar,
                const In<double>& start, const In<double>& t_scale, const In<double>& tmin,
                const In<double>& tmax, Out<double> t, Out<int32_t> prim, Out<double> bary,
                Out<double> normal, Out<int32_t> micro, Out<uint8_t> below, bool check) const {
        const size_t m = prim_id.size(), n = t.size();
        need("u", u.size(), m);
        need("v", v.size(), m);
        need("Ng", ng.size(), 3 * m);
        need("tfar", tfar.size(), m);
        if (begin < 0 || size_t(begin) + m > n)
            throw std::invalid_argument("pretess.decode: rows out of range");
        need("start", start.size(), m);
        need("t_scale", t_scale.size(), m);
        need("tmin", tmin.size(), n);
        need("tmax", tmax.size(), n);
        need("prim", prim.size(), n);
        need("bary", bary.size(), 2 * n);
        need("normal", normal.size(), 3 * n);
        need("micro", micro.size(), n);
        need("below", below.size(), n);
        const int32_t* id = prim_id.data();
        const float *pu = u.data(), *pv = v.data(), *pn = ng.data(), *pt = tfar.data();
        const double *ps = start.data(), *pk = t_scale.data(), *t0 = tmin.data(),
                     *t1 = tmax.data();
        double *ot = t.data(), *ob = bary.data(), *on = normal.data();
        int32_t *op = prim.data(), *om = micro.data();
        uint8_t* obl = below.data();
        const int64_t total = num_triangles_;
        nb::gil_scoped_release release;
        decode_hits(index_, total, id, pu, pv, pn, pt, ps, pk, t0, t1, check, int64_t(begin),
                    int64_t(m), ot, op, ob, on, om, obl);
    }

    // The optional precision step: every hit (micro >= 0) recomputed in double on the stored
    // points of the micro-triangle Embree named (refine_hit), in place, then checked against
    // [tmin, tmax] again (a hit that now lies before tmin is flagged in `below`, one beyond
    // tmax dropped). Returns the number of triangles degenerate along their ray (dropped).
    int64_t refine(const In<int32_t>& micro, const In<double>& origins, const In<double>& dirs,
                   const In<double>& tmin, const In<double>& tmax, int threads, Out<double> t,
                   Out<int32_t> prim, Out<double> bary, Out<double> normal,
                   Out<uint8_t> below) const {
        if (points_.empty())
            throw std::runtime_error("pretess.refine: prepared without refine_t");
        const size_t n = micro.size();
        need("t", t.size(), n);
        need("prim", prim.size(), n);
        need("bary", bary.size(), 2 * n);
        need("normal", normal.size(), 3 * n);
        need("below", below.size(), n);
        const int32_t* id = micro.data();
        const HitRows out{t.data(), prim.data(), bary.data(), normal.data()};
        uint8_t* obl = below.data();
        const int nt = resolve_threads(threads);
        std::vector<int64_t> degenerate(size_t(nt), 0);
        bind::for_each_ray(origins, dirs, tmin, tmax, nt, [&](int64_t i, const Ray& r, int tid) {
            if (id[i] < 0) return;
            MicroHit h;
            const bool ok = refine_hit(mesh_, layout_, face_offset_.data(), uniform_N_,
                                       points_.data(), r, id[i], h);
            if (!ok) ++degenerate[size_t(tid)];
            if (ok && h.t < r.tmin) obl[i] = 1;
            if (!ok || !(h.t >= r.tmin && h.t <= r.tmax))
                out.miss(i);
            else
                out.put(i, h);
        });
        int64_t deg = 0;
        for (int64_t x : degenerate) deg += x;
        return deg;
    }

    // Bytes held here: the shared scene and levels, face_offset, and with refinement the
    // double points (24 B per vertex) and the vertex layout (O(F + V)).
    size_t memory_bytes() const {
        return at_.memory_bytes() + face_offset_.size() * sizeof(int64_t) +
               points_.size() * sizeof(double) + refine_layout_bytes();
    }
    size_t refine_bytes() const {
        return points_.size() * sizeof(double) + refine_layout_bytes();
    }
    int64_t num_vertices() const { return num_vertices_; }
    int64_t num_triangles() const { return num_triangles_; }
    nb::dict frame() const {
        nb::dict r;
        r["centre"] = nb::make_tuple(frame_.centre[0], frame_.centre[1], frame_.centre[2]);
        r["scale"] = frame_.scale;
        r["lo"] = nb::make_tuple(frame_.lo[0], frame_.lo[1], frame_.lo[2]);
        r["hi"] = nb::make_tuple(frame_.hi[0], frame_.hi[1], frame_.hi[2]);
        return r;
    }
    bool refines() const { return !points_.empty(); }
    const SceneData& scene() const { return at_.scene(); }

private:
    size_t refine_layout_bytes() const {
        return layout_.edge_first.size() * sizeof(int64_t) + layout_.edge_owner.size() +
               layout_.vert_owner.size() * sizeof(int32_t) +
               layout_.face_first.size() * sizeof(int64_t);
    }

    bind::LeveledScene at_;
    MeshView mesh_;
    detail::Layout layout_;
    EmbreeFrame frame_;
    std::vector<float> image_;
    std::vector<int32_t> indices_;
    std::vector<int64_t> face_offset_;
    std::vector<double> points_;
    std::vector<int32_t> levels_;
    int uniform_N_ = 0;
    MicroIndex index_;
    int64_t num_vertices_ = 0, num_triangles_ = 0;
    bool taken_ = false;
};

}  // namespace

NB_MODULE(_pretess, m) {
    m.doc() = "Level-N tessellation of displaced meshes, pretess's float32 frame and rays, and "
              "the decode and refinement of Embree hits (pretess).";
    m.def("tessellate", &tessellate_py, nb::arg("scene"), nb::arg("N"), nb::arg("threads") = 0,
          "Welded level-N micro-surface of a SceneData: float32 vertices (nv,3) in world "
          "coordinates, int32 indices (nt,3), and int64 face_offset (F+1,) (face f owns "
          "micro-triangles face_offset[f]..[f+1]).");
    nb::class_<Core>(m, "Core")
        .def(nb::init<const SceneData&, const In<int32_t>&, bool, int>(), nb::arg("scene"),
             nb::arg("N"), nb::arg("keep_points"), nb::arg("threads") = 0,
             nb::keep_alive<1, 2>())
        .def("take_mesh", &Core::take_mesh,
             "The float32 image in the frame (vertices (nv,3)) and indices (nt,3), once.")
        .def("rays", &Core::rays, nb::arg("origins"), nb::arg("directions"),
             nb::arg("t_start"), nb::arg("t_max"), nb::arg("margin"), nb::arg("back_off"),
             nb::arg("threads"), nb::arg("o32").noconvert(), nb::arg("d32").noconvert(),
             nb::arg("tfar").noconvert(), nb::arg("start").noconvert(),
             nb::arg("t_scale").noconvert(),
             "Fills float32 Embree rays in the frame over [t_start, t_max], each ray's start s "
             "and t_scale (t = s + t_scale t_embree, a power of two).")
        .def("decode", &Core::decode, nb::arg("begin"), nb::arg("prim_id"), nb::arg("u"),
             nb::arg("v"), nb::arg("ng"), nb::arg("tfar"), nb::arg("start"),
             nb::arg("t_scale"), nb::arg("tmin"), nb::arg("tmax"), nb::arg("t").noconvert(),
             nb::arg("prim").noconvert(), nb::arg("bary").noconvert(),
             nb::arg("normal").noconvert(), nb::arg("micro").noconvert(),
             nb::arg("below").noconvert(), nb::arg("check"),
             "Embree's hits of rows begin.. in base terms, in place (with check, only inside "
             "[tmin, tmax]).")
        .def("refine", &Core::refine, nb::arg("micro"), nb::arg("origins"),
             nb::arg("directions"), nb::arg("tmin"), nb::arg("tmax"), nb::arg("threads"),
             nb::arg("t").noconvert(), nb::arg("prim").noconvert(), nb::arg("bary").noconvert(),
             nb::arg("normal").noconvert(), nb::arg("below").noconvert(),
             "Every hit recomputed in double on its stored micro-triangle, in place; returns "
             "the count of degenerate triangles.")
        .def("memory_bytes", &Core::memory_bytes)
        .def("refine_bytes", &Core::refine_bytes)
        .def_prop_ro("num_vertices", &Core::num_vertices)
        .def_prop_ro("num_triangles", &Core::num_triangles)
        .def_prop_ro("refines", &Core::refines)
        .def("frame", &Core::frame)
        .def_prop_ro("scene", &Core::scene, nb::rv_policy::reference);
}
