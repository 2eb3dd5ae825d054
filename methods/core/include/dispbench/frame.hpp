// The tracers' internal frame: a power-of-two change of length units that brings a scene far
// from unit size (the README's range is 1e-100 to 1e100) near 1, where the kernels' products
// of coordinates neither overflow nor underflow.
//
// Why. The kernels multiply up to about eight coordinates (ShellSlabs: the cross product of
// two edge vectors crossed with a third, then dotted with a point; direct's `tiny` test:
// sigma^2 against |n|^2 |d|^2 |rel|^2), and the BVHs store float boxes. In the user's units a
// scene of size 1e42 has float boxes at infinity and eighth powers past 1e308 (every method
// missed every ray from 1e42 up), and one of size 1e-78 has fourth powers below the smallest
// double (march missed from 1e-78).
//
// How. A scene whose shell reaches a magnitude m outside [2^-kFrameOrdinaryExp,
// 2^kFrameOrdinaryExp] is traced in units where it reaches [1, 2): lengths (vertices,
// bounds, heights, ray origins, t bounds, march's step) are multiplied by 2^e, e = -ilogb(m),
// and hit distances by 2^-e on the way out. Multiplying by a power of two is exact in binary
// floating point (short of overflow and underflow), and every operation of the kernels
// commutes with it except their absolute constants, of which there are none that matter (all
// tolerances are relative to a length of the scene or the ray). So the hits are the hits of
// the same scene traced at unit size, scaled back exactly; the displacement is evaluated at
// the user's point (DispProgram::frame_scale). Directions are not rescaled: t = 2^-e t'
// follows from o' = 2^e o alone. Inside the ordinary range e = 0 and nothing changes: the
// hits there are bitwise those of the code without a frame.
//
// Limit. Ray origins are refused when their internal magnitude exceeds kMaxInternalCoord
// (the range the kernels are checked on at unit scale: origins up to 1e100 from a unit scene
// give first hits correct to the rounding of the origin). Only a scene scaled up (e > 0, a
// tiny scene) can meet the limit: an origin more than about 1e100 times the shell's reach.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <vector>

#include "dispbench/scene_data.hpp"

namespace dispbench {

// Shell reaches in [2^-40, 2^40] (about 9e-13 to 1.1e12) are traced in the user's units.
constexpr int kFrameOrdinaryExp = 40;
// Largest ray-origin magnitude in internal units (see "Limit" above).
constexpr double kMaxInternalCoord = 1e100;

struct Frame {
    int exponent = 0;     // internal length = user length * 2^exponent
    double scale = 1.0;   // 2^exponent
    double unscale = 1.0; // 2^-exponent

    Frame() = default;
    explicit Frame(int e) : exponent(e), scale(std::ldexp(1.0, e)), unscale(std::ldexp(1.0, -e)) {}

    // The frame for a shell that reaches magnitude m (0 or not finite: the user's units).
    static Frame for_reach(double m) {
        if (!(m > 0) || !std::isfinite(m)) return Frame();
        const int e = std::ilogb(m);  // m in [2^e, 2^(e+1))
        if (e >= -kFrameOrdinaryExp && e <= kFrameOrdinaryExp) return Frame();
        // Clamped so that 2^+-exponent stay finite (the Python layer refuses scenes below
        // 1e-100, so only a direct caller of the extension reaches the clamp).
        return Frame(std::clamp(-e, -1000, 1000));
    }
};

// The largest coordinate magnitude of a scene's shell: max |vertex| + max |h| max |normal|
// (an upper bound of every shell corner p + h n); bounds must be set.
inline double shell_reach(const SceneData& s) {
    double v = 0, n = 0, h = 0;
    for (double x : s.vertices) v = std::max(v, std::fabs(x));
    for (double x : s.normals) n = std::max(n, std::fabs(x));
    for (double x : s.h_lo) h = std::max(h, std::fabs(x));
    for (double x : s.h_hi) h = std::max(h, std::fabs(x));
    return v + h * n;
}

// A scene's lengths in a tracer's frame: the vertices and bounds scaled (owned here when the
// frame is not the identity), everything else read from the shared scene.
class FramedGeometry {
public:
    FramedGeometry() = default;
    FramedGeometry(const SceneData& s, Frame fr) : frame_(fr) {
        if (fr.exponent == 0) return;
        auto scaled = [&](const std::vector<double>& a) {
            std::vector<double> b(a.size());
            for (size_t i = 0; i < a.size(); ++i) b[i] = a[i] * fr.scale;
            return b;
        };
        vertices_ = scaled(s.vertices);
        h_lo_ = scaled(s.h_lo);
        h_hi_ = scaled(s.h_hi);
    }

    const Frame& frame() const { return frame_; }
    // m (a view of the shared scene) with this frame's lengths.
    MeshView apply(MeshView m) const {
        if (frame_.exponent == 0) return m;
        m.vertices = vertices_.data();
        m.h_lo = h_lo_.data();
        m.h_hi = h_hi_.data();
        return m;
    }
    DispProgram apply(DispProgram p) const {
        p.frame_scale = frame_.scale;
        p.frame_unscale = frame_.unscale;
        return p;
    }
    size_t memory_bytes() const {
        return (vertices_.capacity() + h_lo_.capacity() + h_hi_.capacity()) * sizeof(double);
    }

private:
    Frame frame_;
    std::vector<double> vertices_, h_lo_, h_hi_;
};

// Refuses (std::invalid_argument, naming the first such ray and the limit in user units)
// origins whose internal magnitude would pass kMaxInternalCoord; called before the rays are
// traced, outside the threads.
inline void check_frame_origins(const Frame& fr, const double* o, size_t n) {
    if (fr.exponent <= 0) return;  // scaled down or not at all: never past the Python limit
    const double limit = kMaxInternalCoord * fr.unscale;
    for (size_t i = 0; i < n; ++i)
        for (int k = 0; k < 3; ++k)
            if (std::fabs(o[3 * i + k]) > limit) {
                char msg[256];
                std::snprintf(msg, sizeof msg,
                              "trace: origins[%zu] has a coordinate %.6g, beyond %.6g: for a "
                              "scene this small (it reaches %.6g) the tracers take origins up "
                              "to 1e100 times its size; start the ray nearer the scene",
                              i, o[3 * i + k], limit, std::ldexp(1.0, -fr.exponent));
                throw std::invalid_argument(msg);
            }
}

// A ray's origin and t bounds in the frame (origins checked by check_frame_origins).
inline void frame_ray(const Frame& fr, V3& o, double& tmin, double& tmax) {
    if (fr.exponent == 0) return;
    o = fr.scale * o;
    tmin *= fr.scale;
    tmax *= fr.scale;
}

}  // namespace dispbench
