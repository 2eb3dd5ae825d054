// The native Embree baselines' world-frame float32 ray and double refinement (embree,
// embreegrid). pretess moved to a scene-centred float32 frame and a refinement on stored double
// points (tessellate.hpp: EmbreeFrame, refine_hit); the native methods keep the earlier scheme, which
// stores no double points: Embree's float32 ray in world coordinates, and the hit recomputed on
// the micro-triangle Embree names from grid_point (the very triangle direct tests). Scenes far
// from unit size or origin lose float32 precision here as pretess's world frame did
// (docs/embree.md, "Rays, the interval and precision").
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "dispbench/grid.hpp"
#include "dispbench/ray.hpp"
#include "dispbench/tessellate.hpp"
#include "dispbench/vec.hpp"

namespace dispbench::embree {

// The double-precision hit of a ray on the micro-triangle that Embree named (id): the cell's
// three corners are rebuilt with grid_point (so this is the very triangle `direct` tests, not
// its float32 rounding) and intersected with the shear transform of the watertight test. Embree
// decides hit or miss on the float32 surface; this gives t, barycentrics and normal to double
// precision. A ray that passed inside the float32 triangle but, by its rounding, just outside
// the double one gets the double plane's t and its weights clamped into the triangle.
// False only for a triangle that is degenerate as seen along the ray (det == 0).
inline bool micro_hit(const MeshView& m, const DispProgram& prog, const int64_t* face_offset,
                      const Ray& r, int64_t id, MicroHit& out) {
    const int64_t F = m.num_faces;
    const int64_t f =
        int64_t(std::upper_bound(face_offset, face_offset + F + 1, id) - face_offset) - 1;
    const int N = m.N[f];
    const CellCorners cc = cell_of_local(N, id - face_offset[f]);
    const FaceGrid fg(m, prog, f, N);  // the face's constants once for its three corners
    GridPoint g[3];
    for (int q = 0; q < 3; ++q) g[q] = fg.point(cc.g[q][0], cc.g[q][1], cc.g[q][2]);
    const V3 S[3] = {g[0].S, g[1].S, g[2].S};
    double w[3], s;
    if (!sheared_plane_hit(r, S, out.t, w, s)) return false;
    double bb = 0, bc = 0;
    for (int q = 0; q < 3; ++q) {
        bb += w[q] * g[q].bary[1];
        bc += w[q] * g[q].bary[2];
    }
    out.prim = int32_t(f);
    out.b = bb / s;
    out.c = bc / s;
    out.normal = normalize(cross(g[1].S - g[0].S, g[2].S - g[0].S));
    return true;
}

// Embree's float32 ray for one double ray traced over [t_start, t_max]: the origin moved to
// o + s d, the direction, and tfar = t_max - s reaching past t_max by `margin` of
// (|t span| + |o + s d|_inf / |d|), then rounded up, so that a hit at exactly t_max is not lost
// to float32 rounding (the double check drops what lies beyond). With back_off, s also starts
// that margin before t_start (a hit at exactly t_start is kept likewise).
inline void embree_world_ray(V3 o, V3 d, double t_start, double t_max, double margin, bool back_off,
                       float o32[3], float d32[3], float& tfar, double& start) {
    const double inv_len = 1.0 / std::max(std::sqrt(dot(d, d)), 1e-300);
    auto reach = [&](double t) {
        const V3 p = o + t * d;
        return std::max({std::fabs(p.x), std::fabs(p.y), std::fabs(p.z)}) * inv_len;
    };
    double s = t_start;
    if (back_off) s -= margin * (std::fabs(t_start) + reach(t_start));
    start = s;
    const V3 p = o + s * d;
    o32[0] = float(p.x), o32[1] = float(p.y), o32[2] = float(p.z);
    // A unit direction: a float32 |d| of 1e-18 or 1e39 would under- or overflow; Embree's t
    // (and tfar) are then lengths, t = start + tfar_embree / |d|.
    d32[0] = float(d.x * inv_len), d32[1] = float(d.y * inv_len), d32[2] = float(d.z * inv_len);
    const double span = t_max - s;
    const double far = (span + margin * (std::fabs(span) + reach(s))) / inv_len;
    const double fmax = double(std::numeric_limits<float>::max());
    if (!(far < fmax)) {
        tfar = std::numeric_limits<float>::max();
        return;
    }
    tfar = std::nextafter(float(far), std::numeric_limits<float>::infinity());
}

}  // namespace dispbench::embree
