// The one result every displaced-surface method returns per ray, and the start of a ray's
// search that every shell method shares.
#pragma once
#include <cmath>
#include <cstdint>

#include "ray.hpp"

namespace dispbench {

// A hit in base-triangle terms: t, the base face, base barycentrics (b, c) of the hit (the
// first corner's weight is 1 - b - c) and the unit geometric normal. A method whose hit
// carries per-ray work counters extends it (DirectHit, HierHit, MarchHit, CacheHit derive from
// it, so a kernel's face search can write the SurfaceHit part of any of them in place).
// TriHit (ray.hpp) stays apart: it is one triangle's t and weights, before any face is named.
struct SurfaceHit {
    double t;
    int32_t prim;  // the base face (the Hits arrays' name)
    double b, c;
    V3 normal;
};

// Resets hit to "no hit" (and any counters of a derived hit to their zero defaults) and
// returns the ray's initial t_best: hits are taken in the closed interval [t_min, t_max]
// (README), and the tests are t < t_best, so t_best starts one ulp above t_max.
template <class H>
inline double start_hit(H& hit, const Ray& r) {
    hit = H{};
    hit.t = INFINITY;
    hit.prim = -1;
    hit.b = hit.c = 0;
    hit.normal = V3(0, 0, 0);
    return std::nextafter(r.tmax, INFINITY);
}

// Records a nearer hit found on face f.
inline void set_hit(SurfaceHit& hit, double t, int32_t f, double b, double c, const V3& normal) {
    hit.t = t;
    hit.prim = f;
    hit.b = b;
    hit.c = c;
    hit.normal = normal;
}

}  // namespace dispbench
