// The native Embree 3 baselines' common part (embree, embreegrid, embreesubdiv): a device that
// measures its own memory, a scene with the build quality and flags as parameters, and the ray
// driver that traces double rays through Embree's float32 ones (single rays or packets of 4, 8,
// 16 in their given order) and maps each first hit back to base-triangle terms with a
// method's mapper. No Python here; the bindings (embree_binding.hpp) convert the arrays.
//
// Memory. The device's memory monitor (rtcSetDeviceMemoryMonitorFunction) is called by Embree
// for every buffer, BVH node block and primitive array it allocates or frees, from any of its
// threads; the atomic sum is Embree's memory, measured, not estimated. A budget (bytes) makes
// the monitor refuse an allocation beyond it: Embree then cancels the build with
// RTC_ERROR_OUT_OF_MEMORY, which becomes std::bad_alloc (Python's MemoryError).
//
// Rays. Each double ray o + t d over [t_min, t_max] becomes Embree's float32 ray from
// o + s d, s a little before t_min, with a unit direction and tfar a little past t_max
// (embree_world_ray in embree_refine.hpp, pretess's scheme before its scene-centred frame). The mapper turns Embree's hit into a
// double t (refined on the named micro-triangle, or Embree's own float32 t); a hit whose t
// lies before t_min in double is retraced from t_min, then from a little further on, at most
// kRetraceRounds times (then dropped and counted), exactly as pretess does.
#pragma once
#include <embree3/rtcore.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <mutex>
#include <new>
#include <stdexcept>
#include <string>
#include <vector>

#include "dispbench/parallel.hpp"
#include "dispbench/ray.hpp"
#include "dispbench/tessellate.hpp"
#include "embree_refine.hpp"
#include "dispbench/vec.hpp"

namespace dispbench::embree {

// Embree's tfar reaches this fraction of (t span + origin magnitude / |d|) past t_max (64
// float32 ulps): pretess's TFAR_MARGIN.
inline constexpr double kTfarMargin = 1.0 / 131072.0;  // 2^-17
inline constexpr int kRetraceRounds = 4;

inline const char* error_name(RTCError e) {
    switch (e) {
        case RTC_ERROR_NONE: return "RTC_ERROR_NONE";
        case RTC_ERROR_UNKNOWN: return "RTC_ERROR_UNKNOWN";
        case RTC_ERROR_INVALID_ARGUMENT: return "RTC_ERROR_INVALID_ARGUMENT";
        case RTC_ERROR_INVALID_OPERATION: return "RTC_ERROR_INVALID_OPERATION";
        case RTC_ERROR_OUT_OF_MEMORY: return "RTC_ERROR_OUT_OF_MEMORY";
        case RTC_ERROR_UNSUPPORTED_CPU: return "RTC_ERROR_UNSUPPORTED_CPU";
        case RTC_ERROR_CANCELLED: return "RTC_ERROR_CANCELLED";
    }
    return "RTC_ERROR_?";
}

// The version of the Embree library this extension is linked against, as "3.13.5".
inline std::string library_version() {
    RTCDevice d = rtcNewDevice("verbose=0,threads=1");
    if (!d) return "";
    const ssize_t v = rtcGetDeviceProperty(d, RTC_DEVICE_PROPERTY_VERSION);
    rtcReleaseDevice(d);
    return std::to_string(v / 10000) + "." + std::to_string(v / 100 % 100) + "." +
           std::to_string(v % 100);
}

// An Embree device whose memory is measured by its monitor callback. Must outlive every scene
// made on it (members of a kernel: the Device first).
class Device {
public:
    explicit Device(int64_t budget_bytes) : budget_(budget_bytes) {
        dev_ = rtcNewDevice("verbose=0");
        if (!dev_)
            throw std::runtime_error(std::string("embree: rtcNewDevice failed: ") +
                                     error_name(rtcGetDeviceError(nullptr)));
        rtcSetDeviceErrorFunction(dev_, &Device::on_error, this);
        rtcSetDeviceMemoryMonitorFunction(dev_, &Device::on_memory, this);
    }
    ~Device() {
        if (dev_) rtcReleaseDevice(dev_);
    }
    Device(const Device&) = delete;
    Device& operator=(const Device&) = delete;

    RTCDevice get() const { return dev_; }
    int64_t bytes() const { return bytes_.load(); }
    int64_t peak_bytes() const { return peak_.load(); }
    bool native_packets(int k) const {
        const RTCDeviceProperty p = k == 4 ? RTC_DEVICE_PROPERTY_NATIVE_RAY4_SUPPORTED
                                  : k == 8 ? RTC_DEVICE_PROPERTY_NATIVE_RAY8_SUPPORTED
                                           : RTC_DEVICE_PROPERTY_NATIVE_RAY16_SUPPORTED;
        return rtcGetDeviceProperty(dev_, p) != 0;
    }

    // Throws the first error Embree reported since the last check (bad_alloc for memory).
    void check(const char* what) {
        std::lock_guard<std::mutex> lock(mu_);
        if (err_ == RTC_ERROR_NONE) return;
        const RTCError e = err_;
        const std::string msg = msg_;
        err_ = RTC_ERROR_NONE;
        msg_.clear();
        if (e == RTC_ERROR_OUT_OF_MEMORY) throw std::bad_alloc();
        throw std::runtime_error(std::string("embree: ") + what + ": " + error_name(e) +
                                 (msg.empty() ? "" : " (" + msg + ")"));
    }
    bool out_of_memory() const { return refused_.load(); }

private:
    static void on_error(void* self, RTCError code, const char* str) {
        auto* d = static_cast<Device*>(self);
        std::lock_guard<std::mutex> lock(d->mu_);
        if (d->err_ == RTC_ERROR_NONE) {
            d->err_ = code;
            d->msg_ = str ? str : "";
        }
    }
    // Called before an allocation (bytes > 0) and after a free (bytes < 0), from any thread.
    static bool on_memory(void* self, ssize_t bytes, bool) {
        auto* d = static_cast<Device*>(self);
        const int64_t now = d->bytes_.fetch_add(int64_t(bytes)) + int64_t(bytes);
        if (bytes > 0 && d->budget_ > 0 && now > d->budget_) {
            d->bytes_.fetch_sub(int64_t(bytes));  // refused: Embree allocates nothing
            d->refused_.store(true);
            return false;
        }
        int64_t p = d->peak_.load();
        while (now > p && !d->peak_.compare_exchange_weak(p, now)) {}
        return true;
    }

    RTCDevice dev_ = nullptr;
    int64_t budget_;
    std::atomic<int64_t> bytes_{0}, peak_{0};
    std::atomic<bool> refused_{false};
    std::mutex mu_;
    RTCError err_ = RTC_ERROR_NONE;
    std::string msg_;
};

// Scene flags and build quality, as the methods' parameters name them.
struct SceneOptions {
    bool robust = true;   // RTC_SCENE_FLAG_ROBUST
    bool compact = false; // RTC_SCENE_FLAG_COMPACT
    int quality = 2;      // RTCBuildQuality: 0 low, 1 medium, 2 high
};

inline RTCBuildQuality build_quality(int q) {
    if (q < 0 || q > 2) throw std::invalid_argument("quality: must be 0, 1 or 2");
    return q == 0 ? RTC_BUILD_QUALITY_LOW
                  : (q == 1 ? RTC_BUILD_QUALITY_MEDIUM : RTC_BUILD_QUALITY_HIGH);
}

// One Embree scene on a Device, released with it.
class Scene {
public:
    Scene(Device& dev, const SceneOptions& opt) : dev_(dev) {
        s_ = rtcNewScene(dev.get());
        dev.check("rtcNewScene");
        int flags = RTC_SCENE_FLAG_NONE;
        if (opt.robust) flags |= RTC_SCENE_FLAG_ROBUST;
        if (opt.compact) flags |= RTC_SCENE_FLAG_COMPACT;
        rtcSetSceneFlags(s_, RTCSceneFlags(flags));
        rtcSetSceneBuildQuality(s_, build_quality(opt.quality));
        dev.check("rtcSetSceneFlags");
    }
    ~Scene() {
        if (s_) rtcReleaseScene(s_);
    }
    Scene(const Scene&) = delete;
    Scene& operator=(const Scene&) = delete;

    RTCScene get() const { return s_; }
    // Commits and attaches a geometry (the scene holds the only reference afterwards).
    void attach(RTCGeometry g) {
        rtcCommitGeometry(g);
        rtcAttachGeometry(s_, g);
        rtcReleaseGeometry(g);
        dev_.check("rtcCommitGeometry");
    }
    // Builds the BVH (and, for subdivision geometry, tessellates and displaces).
    void commit() {
        rtcCommitScene(s_);
        dev_.check("rtcCommitScene");
    }

private:
    Device& dev_;
    RTCScene s_ = nullptr;
};

// Embree's answer for one ray, before mapping.
struct RawHit {
    unsigned prim;
    float u, v, ng[3], tfar;
    double start;  // the Embree ray starts at o + start d
};

// What a mapper makes of a RawHit: a hit in base-triangle terms with a double t (checked
// against the interval by the driver), or no hit (a degenerate cell: counted).
// A hit in base-triangle terms: the shared kit's (tessellate.hpp).
using MappedHit = MicroHit;

// Per-thread totals of a trace call.
struct TraceStats {
    int64_t retraced = 0, dropped_below_t_min = 0, degenerate = 0;
    double refine_s = 0;  // wall seconds of the refinement pass (trace_rays' refine_apart)
};

// Output arrays of a trace call, n rays each (t, prim, bary (n,2), normal (n,3)): the shared
// kit's rows (tessellate.hpp).
using HitOut = HitRows;

namespace detail {

// Embree's float32 ray for ray r over [t_start, t_max]; false if it does not fit in float32
// (a coordinate beyond float's range: no hit, as for pretess, without asking Embree).
inline bool make_embree_ray(const Ray& r, double t_start, bool back_off, float o[3], float d[3],
                            float& tfar, double& start) {
    embree_world_ray(r.o, r.d, t_start, r.tmax, kTfarMargin, back_off, o, d, tfar, start);
    for (int q = 0; q < 3; ++q)
        if (!std::isfinite(o[q]) || !std::isfinite(d[q])) return false;
    return tfar >= 0.0f;
}

inline void init_ray(RTCRayHit& rh, const float o[3], const float d[3], float tfar) {
    rh.ray.org_x = o[0], rh.ray.org_y = o[1], rh.ray.org_z = o[2];
    rh.ray.dir_x = d[0], rh.ray.dir_y = d[1], rh.ray.dir_z = d[2];
    rh.ray.tnear = 0.0f;
    rh.ray.tfar = tfar;
    rh.ray.time = 0.0f;
    rh.ray.mask = 0xFFFFFFFFu;
    rh.ray.id = 0;
    rh.ray.flags = 0;
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
}

// One packet of K rays: Embree's RTCRayHitK and its valid mask, aligned as Embree requires.
template <int K>
struct Packet;
template <>
struct Packet<4> {
    alignas(16) int valid[4];
    RTCRayHit4 rh;
    static void intersect(RTCScene s, RTCIntersectContext* c, Packet& p) {
        rtcIntersect4(p.valid, s, c, &p.rh);
    }
};
template <>
struct Packet<8> {
    alignas(32) int valid[8];
    RTCRayHit8 rh;
    static void intersect(RTCScene s, RTCIntersectContext* c, Packet& p) {
        rtcIntersect8(p.valid, s, c, &p.rh);
    }
};
template <>
struct Packet<16> {
    alignas(64) int valid[16];
    RTCRayHit16 rh;
    static void intersect(RTCScene s, RTCIntersectContext* c, Packet& p) {
        rtcIntersect16(p.valid, s, c, &p.rh);
    }
};

template <int K>
void set_lane(Packet<K>& p, int l, const float o[3], const float d[3], float tfar) {
    auto& r = p.rh.ray;
    r.org_x[l] = o[0], r.org_y[l] = o[1], r.org_z[l] = o[2];
    r.dir_x[l] = d[0], r.dir_y[l] = d[1], r.dir_z[l] = d[2];
    r.tnear[l] = 0.0f;
    r.tfar[l] = tfar;
    r.time[l] = 0.0f;
    r.mask[l] = 0xFFFFFFFFu;
    r.id[l] = unsigned(l);
    r.flags[l] = 0;
    p.rh.hit.geomID[l] = RTC_INVALID_GEOMETRY_ID;
    p.rh.hit.instID[0][l] = RTC_INVALID_GEOMETRY_ID;
}

template <int K>
bool lane_hit(const Packet<K>& p, int l, double start, RawHit& h) {
    if (p.rh.hit.geomID[l] == RTC_INVALID_GEOMETRY_ID) return false;
    h.prim = p.rh.hit.primID[l];
    h.u = p.rh.hit.u[l];
    h.v = p.rh.hit.v[l];
    h.ng[0] = p.rh.hit.Ng_x[l], h.ng[1] = p.rh.hit.Ng_y[l], h.ng[2] = p.rh.hit.Ng_z[l];
    h.tfar = p.rh.ray.tfar[l];
    h.start = start;
    return true;
}

inline bool single_hit(const RTCRayHit& rh, double start, RawHit& h) {
    if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return false;
    h.prim = rh.hit.primID;
    h.u = rh.hit.u;
    h.v = rh.hit.v;
    h.ng[0] = rh.hit.Ng_x, h.ng[1] = rh.hit.Ng_y, h.ng[2] = rh.hit.Ng_z;
    h.tfar = rh.ray.tfar;
    h.start = start;
    return true;
}

// Embree's own float32 t as a double t of the caller's ray (the Embree ray has a unit
// direction, so its t is a length).
inline double embree_t(const Ray& r, const RawHit& h) {
    return h.start + double(h.tfar) / std::sqrt(dot(r.d, r.d));
}

}  // namespace detail

// Traces rays [0, n) over `threads` std::threads in packets of `packet` (1, 4, 8, 16)
// consecutive rays, mapping hits with map(ray, raw, mapped) -> bool (false: a degenerate
// cell, no hit). Writes out; returns the summed stats. Must be called without the GIL.
//
// With `refine_apart` (a mapper that refines in double, the optional precision step of
// docs/timing.md) the work runs in three passes over all rays so that the refinement is timed
// alone: Embree's traversal keeps each ray's raw hit (40 B a ray, one allocation per call),
// then the mapping (the refinement) and the interval check, timed into stats.refine_s (wall
// seconds), then the retrace of the hits that landed before t_min (Embree again: trace time).
// Each ray meets the same steps in the same order as in one pass, so the answers are the same.
template <class Map>
TraceStats trace_rays(RTCScene scene, const double* o, const double* d, const double* tmin,
                      const double* tmax, int64_t n, int threads, int packet, const Map& map,
                      const HitOut& out, bool refine_apart = false) {
    if (packet != 1 && packet != 4 && packet != 8 && packet != 16)
        throw std::invalid_argument("packet: must be 1, 4, 8 or 16");
    const int nt = resolve_threads(threads);
    std::vector<TraceStats> stats(static_cast<size_t>(nt));

    auto ray_at = [&](int64_t i) {
        return make_ray(load3(o + 3 * i), load3(d + 3 * i), tmin[i], tmax[i]);
    };
    // Maps Embree's first hit of ray i (or its absence) into out; true if the hit lies before
    // t_min in double (the caller retraces).
    auto finish = [&](int64_t i, const Ray& r, const RawHit* raw, TraceStats& st) {
        if (!raw) {
            out.miss(i);
            return false;
        }
        MappedHit h;
        if (!map(r, *raw, h)) {
            ++st.degenerate;
            out.miss(i);
            return false;
        }
        if (h.t < r.tmin) {
            out.miss(i);
            return true;
        }
        if (!(h.t <= r.tmax)) {
            out.miss(i);
            return false;
        }
        out.put(i, h);
        return false;
    };
    // A ray whose first hit lies before t_min: traced again from t_min, then from a little
    // further on each round (pretess's rule).
    auto retrace = [&](int64_t i, const Ray& r, RTCIntersectContext* ctx, TraceStats& st) {
        for (int k = 0; k < kRetraceRounds; ++k) {
            ++st.retraced;
            double s = r.tmin;
            if (k > 0) {
                const V3 p = r.o + r.tmin * r.d;
                const double reach = std::max({std::fabs(p.x), std::fabs(p.y), std::fabs(p.z)}) /
                                     std::max(std::sqrt(dot(r.d, r.d)), 1e-300);
                s += std::ldexp(1.0, k - 21) * (std::fabs(r.tmin) + reach);
            }
            float o32[3], d32[3], tfar;
            double start;
            if (!detail::make_embree_ray(r, s, false, o32, d32, tfar, start)) {
                out.miss(i);
                return;
            }
            RTCRayHit rh;
            detail::init_ray(rh, o32, d32, tfar);
            rtcIntersect1(scene, ctx, &rh);
            RawHit raw;
            const bool any = detail::single_hit(rh, start, raw);
            if (!finish(i, r, any ? &raw : nullptr, st)) return;
        }
        ++st.dropped_below_t_min;
    };

    // With refine_apart: each ray's raw hit and its state (kNone: no Embree ray, a miss;
    // kMiss; kHit), for the refinement pass.
    enum : uint8_t { kNone, kMiss, kHit };
    std::vector<RawHit> raws(refine_apart ? size_t(n) : 0);
    std::vector<uint8_t> state(refine_apart ? size_t(n) : 0);
    // Embree's answer for ray i: finished at once (and retraced if it lies before t_min), or
    // kept for the refinement pass.
    auto sink = [&](int64_t i, const Ray& r, const RawHit* raw, RTCIntersectContext* ctx,
                    TraceStats& st) {
        if (refine_apart) {
            state[size_t(i)] = raw ? kHit : kMiss;
            if (raw) raws[size_t(i)] = *raw;
        } else if (finish(i, r, raw, st)) {
            retrace(i, r, ctx, st);
        }
    };

    auto body_single = [&](int64_t b, int64_t e, int tid) {
        TraceStats& st = stats[size_t(tid)];
        RTCIntersectContext ctx;
        rtcInitIntersectContext(&ctx);
        for (int64_t i = b; i < e; ++i) {
            const Ray r = ray_at(i);
            float o32[3], d32[3], tfar;
            double start;
            if (!detail::make_embree_ray(r, r.tmin, true, o32, d32, tfar, start)) {
                out.miss(i);
                continue;
            }
            RTCRayHit rh;
            detail::init_ray(rh, o32, d32, tfar);
            rtcIntersect1(scene, &ctx, &rh);
            RawHit raw;
            const bool any = detail::single_hit(rh, start, raw);
            sink(i, r, any ? &raw : nullptr, &ctx, st);
        }
    };

    auto body_packets = [&](auto tag, int64_t b, int64_t e, int tid) {
        constexpr int K = decltype(tag)::value;
        TraceStats& st = stats[size_t(tid)];
        RTCIntersectContext ctx;
        rtcInitIntersectContext(&ctx);
        detail::Packet<K> p;
        double start[K];
        for (int64_t pb = b; pb < e; pb += K) {
            const int lanes = int(std::min<int64_t>(K, e - pb));
            for (int l = 0; l < K; ++l) {
                p.valid[l] = 0;
                float o32[3] = {0, 0, 0}, d32[3] = {0, 0, 1}, tfar = 0;
                bool ok = false;
                if (l < lanes) {
                    const Ray r = ray_at(pb + l);
                    ok = detail::make_embree_ray(r, r.tmin, true, o32, d32, tfar, start[l]);
                }
                detail::set_lane(p, l, o32, d32, tfar);
                p.valid[l] = ok ? -1 : 0;
            }
            detail::Packet<K>::intersect(scene, &ctx, p);
            for (int l = 0; l < lanes; ++l) {
                const int64_t i = pb + l;
                const Ray r = ray_at(i);
                RawHit raw;
                const bool any = p.valid[l] != 0 && detail::lane_hit(p, l, start[l], raw);
                sink(i, r, any ? &raw : nullptr, &ctx, st);
            }
        }
    };

    // Chunks of 256 rays (a multiple of every packet size, so packets never straddle two
    // chunks and a ray's packet does not depend on the thread count).
    const int64_t chunk = 256;
    parallel_for(n, nt, [&](int64_t b, int64_t e, int tid) {
        switch (packet) {
            case 4: body_packets(std::integral_constant<int, 4>{}, b, e, tid); break;
            case 8: body_packets(std::integral_constant<int, 8>{}, b, e, tid); break;
            case 16: body_packets(std::integral_constant<int, 16>{}, b, e, tid); break;
            default: body_single(b, e, tid); break;
        }
    }, chunk);
    if (refine_apart) {
        // The refinement pass (timed), then the retrace of the hits it put before t_min.
        std::vector<uint8_t> below(size_t(n), 0);
        const auto t_start = std::chrono::steady_clock::now();
        parallel_for(n, nt, [&](int64_t b, int64_t e, int tid) {
            TraceStats& st = stats[size_t(tid)];
            for (int64_t i = b; i < e; ++i) {
                if (state[size_t(i)] == kNone) continue;
                const RawHit* raw = state[size_t(i)] == kHit ? &raws[size_t(i)] : nullptr;
                below[size_t(i)] = finish(i, ray_at(i), raw, st);
            }
        }, chunk);
        const auto t_end = std::chrono::steady_clock::now();
        parallel_for(n, nt, [&](int64_t b, int64_t e, int tid) {
            TraceStats& st = stats[size_t(tid)];
            RTCIntersectContext ctx;
            rtcInitIntersectContext(&ctx);
            for (int64_t i = b; i < e; ++i)
                if (below[size_t(i)]) retrace(i, ray_at(i), &ctx, st);
        }, chunk);
        stats[0].refine_s = std::chrono::duration<double>(t_end - t_start).count();
    }
    TraceStats total;
    for (const TraceStats& s : stats) {
        total.retraced += s.retraced;
        total.dropped_below_t_min += s.dropped_below_t_min;
        total.degenerate += s.degenerate;
        total.refine_s += s.refine_s;
    }
    return total;
}

// The micro-triangle mapping shared by the two methods that trace the level-N micro-surface
// (embree, embreegrid): the hit on micro-triangle `id` (tessellate.hpp's numbering) with
// Embree's weights (w1, w2) of its corners 1 and 2, refined in double on that triangle
// (refine: micro_hit, pretess's default) or kept as Embree's float32 t and normal.
inline bool map_micro(const MeshView& m, const DispProgram& prog, const int64_t* face_offset,
                      bool refine, const Ray& r, int64_t id, double w1, double w2,
                      const RawHit& raw, MappedHit& h) {
    if (refine) {
        MicroHit mh;
        if (!micro_hit(m, prog, face_offset, r, id, mh)) return false;
        h.t = mh.t, h.prim = mh.prim, h.b = mh.b, h.c = mh.c, h.normal = mh.normal;
        return true;
    }
    micro_to_base(face_offset, m.num_faces, m.N, id, w1, w2, h.prim, h.b, h.c);
    const V3 g(raw.ng[0], raw.ng[1], raw.ng[2]);
    const double len = std::sqrt(dot(g, g));
    if (!(len > 0)) return false;
    h.normal = (1.0 / len) * g;
    h.t = detail::embree_t(r, raw);
    return true;
}

}  // namespace dispbench::embree
