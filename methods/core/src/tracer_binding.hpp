// The one binding of a C++ tracer: a method supplies its kernel (a struct holding what it
// builds, with a per-ray trace), its parameters and its counter and stat names; this file does
// the rest (array conversion, ray checks, GIL release, threads, Hits arrays, per-ray counters,
// the stats dict, memory_bytes). The scene is the data floor's SceneData
// (datasets/displacement_bind.cpp), built once per Scene and held here by reference, its
// Python object kept alive by the tracer's (nb::keep_alive).
//
// A kernel K provides
//   K(const MeshView& mesh, const DispProgram& prog, params...)        all build work
//   void trace(const Ray& r, int64_t ray, int thread, Hit& h, Stats& s) [const]
//   size_t memory_bytes() const                                          bytes beyond the scene
// where Hit has t, prim, b, c, normal and int32 counters and Stats int64 totals, and may
// replace the hooks of bind::Kernel. Its constructor runs with the GIL released, on a thread
// of its own while the calling thread watches for Ctrl-C (build_interruptibly); a kernel
// whose build is long takes a `const Cancel&` after prog, K(mesh, prog, cancel, params...),
// and stops soon after it is set (by throwing any exception).
#pragma once
#include <nanobind/stl/string.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <type_traits>
#include <utility>
#include <vector>

#include "bind_arrays.hpp"
#include "dispbench/checks.hpp"
#include "dispbench/frame.hpp"
#include "dispbench/parallel.hpp"
#include "dispbench/ray.hpp"
#include "dispbench/scene_data.hpp"
#include "dispbench/vec.hpp"

namespace dispbench::bind {

// The four Hits arrays every tracer returns (t, prim, bary (b, c), unit normal), one row per
// ray, written by the kernels' threads and handed to numpy without a copy.
struct HitArrays {
    std::vector<double> t, bary, normal;
    std::vector<int32_t> prim;
    size_t n;

    explicit HitArrays(size_t rays) : t(rays), bary(2 * rays), normal(3 * rays), prim(rays), n(rays) {}

    void set(size_t i, double ti, int32_t p, double b, double c, V3 nrm) {
        t[i] = ti;
        prim[i] = p;
        bary[2 * i] = b;
        bary[2 * i + 1] = c;
        normal[3 * i] = nrm.x;
        normal[3 * i + 1] = nrm.y;
        normal[3 * i + 2] = nrm.z;
    }

    void into(nb::dict& r) {
        r["t"] = out(std::move(t), {n});
        r["prim"] = out(std::move(prim), {n});
        r["bary"] = out(std::move(bary), {n, 2});
        r["normal"] = out(std::move(normal), {n, 3});
    }
};

// Runs body(i, ray, thread) for every ray of a trace call, over `threads` threads, with the
// GIL released; the rays are given to body in frame `fr` (frame.hpp: origins and t bounds
// scaled), the identity unless a tracer asks for its scene's frame.
template <class F>
void for_each_ray(const In<double>& origins, const In<double>& dirs, const In<double>& tmin,
                  const In<double>& tmax, int threads, F&& body, const Frame& fr = Frame()) {
    check::rays(origins.data(), origins.size(), dirs.data(), dirs.size(), tmin.data(),
                tmin.size(), tmax.data(), tmax.size());
    check::threads(threads);
    check_frame_origins(fr, origins.data(), tmin.size());
    const double *o = origins.data(), *d = dirs.data(), *t0 = tmin.data(), *t1 = tmax.data();
    nb::gil_scoped_release release;
    parallel_for(int64_t(tmin.size()), threads, [&](int64_t b, int64_t e, int tid) {
        for (int64_t i = b; i < e; ++i) {
            V3 oi = load3(o + 3 * i);
            double lo = t0[i], hi = t1[i];
            frame_ray(fr, oi, lo, hi);
            body(i, make_ray(oi, load3(d + 3 * i), lo, hi), tid);
        }
    });
}

// A scene at one tracer's levels: the shared SceneData by pointer (rebind: Method.update) and
// the tracer's own N and edge_N. The scene must carry bounds; N one level per face. With
// `framed`, the kernels see the scene in its internal frame (frame.hpp: a scene far from unit
// size scaled by a power of two, its vertices and bounds copied); without, in the user's units.
class LeveledScene {
public:
    LeveledScene(const SceneData& s, const In<int32_t>& N, bool framed = false)
        : scene_(&with_bounds(s)), levels_(s, checked(s, N)), framed_(framed),
          geometry_(s, frame_for(s)) {}

    const SceneData& scene() const { return *scene_; }
    const Levels& levels() const { return levels_; }
    const Frame& frame() const { return geometry_.frame(); }
    MeshView mesh() const { return geometry_.apply(scene_->mesh(levels_)); }
    DispProgram program() const { return geometry_.apply(scene_->program()); }
    // The shared scene is counted in every tracer's bytes: each needs all of it.
    size_t memory_bytes() const {
        return scene_->memory_bytes() + levels_.memory_bytes() + geometry_.memory_bytes();
    }

    // Reads another SceneData over the same base mesh (Method.update): the levels and their
    // conforming edges depend on the mesh alone, so they stay; the framed copies of the
    // vertices and bounds are made again from the new scene. An edit that moves the internal
    // frame (its power of two) is refused: the kernel was built in the old one, and a fresh
    // prepare is what gives the new scene's answers.
    void rebind(const SceneData& s) {
        check::scene(s, true);
        if (s.faces != scene_->faces || s.vertices.size() != scene_->vertices.size())
            check::fail("scene: an update needs the prepared scene's base mesh (" +
                        std::to_string(scene_->num_faces()) + " faces)");
        const Frame fr = frame_for(s);
        if (fr.exponent != geometry_.frame().exponent)
            check::fail("scene: the edit moves the scene's internal frame (scale 2^" +
                        std::to_string(fr.exponent) + " instead of 2^" +
                        std::to_string(geometry_.frame().exponent) + "): prepare again");
        geometry_ = FramedGeometry(s, fr);
        scene_ = &s;
    }

private:
    static const SceneData& with_bounds(const SceneData& s) {
        check::scene(s, true);
        return s;
    }
    static std::vector<int32_t> checked(const SceneData& s, const In<int32_t>& N) {
        check::levels(N.data(), N.is_valid() ? N.size() : 0, s.num_faces());
        return copy(N);
    }

    Frame frame_for(const SceneData& s) const {
        return framed_ ? Frame::for_reach(shell_reach(s)) : Frame();
    }

    const SceneData* scene_;
    Levels levels_;
    bool framed_;
    FramedGeometry geometry_;
};

// A build's cancel flag: set by build_interruptibly when Ctrl-C arrives.
using Cancel = std::atomic<bool>;

// Runs work() on a thread of its own while the calling thread (holding the GIL) waits with
// the GIL released and, every 50 ms, lets Python run its signal handlers
// (PyErr_CheckSignals): on Ctrl-C it sets `cancel`, waits for work to stop and raises the
// KeyboardInterrupt. The kernels stay free of Python: they only read the flag. Off the main
// thread PyErr_CheckSignals does nothing, and the build simply runs to its end.
template <class W>
void build_interruptibly(Cancel& cancel, W&& work) {
    std::mutex mu;
    std::condition_variable cv;
    bool done = false;
    std::exception_ptr err;
    std::thread th([&] {
        try {
            work();
        } catch (...) {
            err = std::current_exception();
        }
        std::lock_guard<std::mutex> lk(mu);
        done = true;
        cv.notify_all();
    });
    bool interrupted = false;
    for (;;) {
        bool finished;
        {
            nb::gil_scoped_release release;
            std::unique_lock<std::mutex> lk(mu);
            finished = cv.wait_for(lk, std::chrono::milliseconds(50), [&] { return done; });
        }
        if (finished) break;
        if (!interrupted && PyErr_CheckSignals() != 0) {
            interrupted = true;  // the handler's exception (KeyboardInterrupt) is now set
            cancel.store(true);
        }
    }
    th.join();
    if (interrupted) throw nb::python_error();
    if (err) std::rethrow_exception(err);
}
// Whether kernel K reuses its build on an update: K::update(mesh, program, faces, n, threads)
// rebuilds what depends on the heights of the n named faces (sorted, distinct) and leaves the
// result bitwise the constructor's on the new scene.
template <class K, class = void>
struct HasUpdate : std::false_type {};
template <class K>
struct HasUpdate<K, std::void_t<decltype(std::declval<K&>().update(
                        std::declval<const MeshView&>(), std::declval<const DispProgram&>(),
                        std::declval<const int32_t*>(), int64_t(0), 0))>> : std::true_type {};

// Default hooks of a kernel.
struct Kernel {
    // Threads of a trace call (0 = all cores).
    int trace_threads(int threads) const { return resolve_threads(threads); }
    // Before the rays of a trace call; what it returns is held until the call's result is
    // built, also when it throws (a kernel whose rays write shared state returns a lock).
    struct NoGuard {};
    NoGuard begin_trace() { return {}; }
    // After them, with the per-thread stats (summed afterwards into the named totals) and the
    // wall time of the rays; may add entries to the result.
    template <class S>
    void end_trace(std::vector<S>&, double /*wall_ns*/, nb::dict&) {}
};

// Hit and Stats of a kernel, read off its trace's signature.
template <class M>
struct TraceSignature;
template <class K, class H, class S>
struct TraceSignature<void (K::*)(const Ray&, int64_t, int, H&, S&)> {
    using Hit = H;
    using Stats = S;
};
template <class K, class H, class S>
struct TraceSignature<void (K::*)(const Ray&, int64_t, int, H&, S&) const>
    : TraceSignature<void (K::*)(const Ray&, int64_t, int, H&, S&)> {};

template <class K>
class Tracer {
public:
    using Hit = typename TraceSignature<decltype(&K::trace)>::Hit;
    using Stats = typename TraceSignature<decltype(&K::trace)>::Stats;
    using Counters = std::vector<std::pair<const char*, int32_t Hit::*>>;
    using Totals = std::vector<std::pair<const char*, int64_t Stats::*>>;

    template <class... P>
    Tracer(const SceneData& scene, const In<int32_t>& N, const P&... params)
        : at_(scene, N, true) {
        Cancel cancel{false};
        build_interruptibly(cancel, [&] {
            if constexpr (std::is_constructible_v<K, const MeshView&, const DispProgram&,
                                                  const Cancel&, const P&...>)
                kernel_.emplace(at_.mesh(), at_.program(), cancel, params...);
            else
                kernel_.emplace(at_.mesh(), at_.program(), params...);
        });
    }

    nb::dict trace(const In<double>& origins, const In<double>& dirs, const In<double>& tmin,
                   const In<double>& tmax, int threads, const Counters& counters,
                   const Totals& totals) {
        check::threads(threads);
        K& k = *kernel_;
        const int nt = k.trace_threads(threads);
        const size_t n = tmin.size();
        HitArrays hits{n};
        std::vector<std::vector<int32_t>> per_ray(counters.size(), std::vector<int32_t>(n));
        std::vector<Stats> stats(size_t(std::max(nt, 1)));
        [[maybe_unused]] auto guard = k.begin_trace();
        const auto start = std::chrono::steady_clock::now();
        const double unscale = at_.frame().unscale;  // hit distances back to the user's units
        for_each_ray(origins, dirs, tmin, tmax, nt, [&](int64_t i, const Ray& r, int tid) {
            Hit h;
            k.trace(r, i, tid, h, stats[size_t(tid)]);
            hits.set(size_t(i), h.t * unscale, h.prim, h.b, h.c, h.normal);
            for (size_t c = 0; c < counters.size(); ++c) per_ray[c][size_t(i)] = h.*counters[c].second;
        }, at_.frame());
        const double wall_ns = double(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                          std::chrono::steady_clock::now() - start).count());
        nb::dict r;
        hits.into(r);
        for (size_t c = 0; c < counters.size(); ++c)
            r[counters[c].first] = out(std::move(per_ray[c]), {n});
        k.end_trace(stats, wall_ns, r);
        for (const auto& [name, field] : totals) {
            int64_t total = 0;
            for (const Stats& s : stats) total += s.*field;
            r[name] = total;
        }
        return r;
    }

    size_t memory_bytes() const { return at_.memory_bytes() + kernel_->memory_bytes(); }
    const K& kernel() const { return *kernel_; }
    const SceneData& scene() const { return at_.scene(); }

    // Trace `scene` (same base mesh) from now on, rebuilding what the named faces' heights
    // change (kernels with HasUpdate only); `owner` is the scene's Python object, held until
    // the next update (the constructor's keep_alive holds the first).
    void update(nb::object owner, const In<int32_t>& faces, int threads) {
        const SceneData& s = nb::cast<const SceneData&>(owner);
        check::threads(threads);
        const int64_t F = s.num_faces(), n = int64_t(faces.size());
        const int32_t* ids = faces.data();
        for (int64_t i = 0; i < n; ++i)
            if (ids[i] < 0 || ids[i] >= F || (i > 0 && ids[i] <= ids[i - 1]))
                check::fail("faces: must be sorted distinct face ids in [0, " +
                            std::to_string(F) + "), got " + std::to_string(ids[i]) +
                            " at index " + std::to_string(i));
        at_.rebind(s);
        held_ = std::move(owner);
        nb::gil_scoped_release release;
        kernel_->update(at_.mesh(), at_.program(), ids, n, resolve_threads(threads));
    }

private:
    LeveledScene at_;
    std::optional<K> kernel_;
    nb::object held_;
};

// Binds Tracer<K> as `name`: __init__(scene, N, params...) with the parameters' nb::arg
// annotations (P... their C++ types), trace(origins, directions, tmin, tmax, threads) returning
// t, prim, bary, normal, the named per-ray counters and stat totals, and memory_bytes(). The
// class is returned for further defs.
template <class K, class... P, class... Args>
nb::class_<Tracer<K>> tracer(nb::module_& m, const char* name, const char* doc,
                             typename Tracer<K>::Counters counters,
                             typename Tracer<K>::Totals totals, const Args&... params) {
    using T = Tracer<K>;
    nb::class_<T> c(m, name, doc);
    c.def(nb::init<const SceneData&, const In<int32_t>&, P...>(), nb::arg("scene"), nb::arg("N"),
          params..., nb::keep_alive<1, 2>());
    c.def(
        "trace",
        [counters, totals](T& t, const In<double>& o, const In<double>& d, const In<double>& t0,
                           const In<double>& t1, int threads) {
            return t.trace(o, d, t0, t1, threads, counters, totals);
        },
        nb::arg("origins"), nb::arg("directions"), nb::arg("tmin"), nb::arg("tmax"),
        nb::arg("threads") = 0);
    c.def("memory_bytes", &T::memory_bytes);
    if constexpr (HasUpdate<K>::value)
        c.def("update", &T::update, nb::arg("scene"), nb::arg("faces"), nb::arg("threads") = 0);
    // The SceneData read (its existing Python object: the tracer holds no copy).
    c.def_prop_ro("scene", &T::scene, nb::rv_policy::reference);
    return c;
}

}  // namespace dispbench::bind
