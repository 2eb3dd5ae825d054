// A ray and the watertight ray/triangle test of Woop, Benthin and Wald (JCGT 2013), in double.
// Shared edges are decided from the same transformed vertex coordinates from both sides, so a
// ray can never slip between two micro-triangles that share an edge.
#pragma once
#include <cmath>
#include <utility>

#include "dispbench/vec.hpp"

namespace dispbench {

struct Ray {
    V3 o, d;
    double tmin, tmax;
    // Shear constants of the watertight test, computed once per ray.
    int kx, ky, kz;
    double Sx, Sy, Sz;
    V3 inv_d;
};

inline Ray make_ray(V3 o, V3 d, double tmin, double tmax) {
    Ray r;
    r.o = o;
    r.d = d;
    r.tmin = tmin;
    r.tmax = tmax;
    double ax = std::fabs(d.x), ay = std::fabs(d.y), az = std::fabs(d.z);
    r.kz = (ax > ay) ? (ax > az ? 0 : 2) : (ay > az ? 1 : 2);
    r.kx = (r.kz + 1) % 3;
    r.ky = (r.kx + 1) % 3;
    if (d[r.kz] < 0) std::swap(r.kx, r.ky);
    r.Sx = d[r.kx] / d[r.kz];
    r.Sy = d[r.ky] / d[r.kz];
    r.Sz = 1.0 / d[r.kz];
    r.inv_d = V3(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
    return r;
}

struct TriHit {
    double t;
    double u, v, w;  // weights of A, B, C
};

// A point relative to the ray's origin in the ray's sheared frame (the frame of the watertight
// test: the ray is the Z axis through the origin, and Z is t for points on the ray).
struct Sheared {
    double x, y, z;
};

// A vector in the sheared frame (no translation), and a point (relative to the origin).
inline Sheared shear_vec(const Ray& r, const V3& a) {
    const double az = a[r.kz];
    return {a[r.kx] - r.Sx * az, a[r.ky] - r.Sy * az, r.Sz * az};
}
inline Sheared shear_point(const Ray& r, const V3& A) { return shear_vec(r, A - r.o); }

// The watertight test on corners already in the sheared frame: a kernel that meets each
// vertex in several triangles (direct's walk: a cell shares two corners with the previous
// one) transforms it once. Bitwise the same as intersect_triangle on the untransformed corners.
inline bool intersect_sheared(const Sheared& a, const Sheared& b, const Sheared& c, double tmin,
                              double tmax, TriHit& out) {
    const double U = c.x * b.y - c.y * b.x;
    const double V = a.x * c.y - a.y * c.x;
    const double W = b.x * a.y - b.y * a.x;
    if ((U < 0 || V < 0 || W < 0) && (U > 0 || V > 0 || W > 0)) return false;
    const double det = U + V + W;
    if (det == 0) return false;
    const double T = U * a.z + V * b.z + W * c.z;
    const double t = T / det;
    if (!(t >= tmin && t < tmax)) return false;
    out.t = t;
    out.u = U / det;
    out.v = V / det;
    out.w = W / det;
    return true;
}

// Hit of triangle (A, B, C) with t in [tmin, tmax); false otherwise.
inline bool intersect_triangle(const Ray& r, V3 A, V3 B, V3 C, double tmin, double tmax,
                               TriHit& out) {
    return intersect_sheared(shear_point(r, A), shear_point(r, B), shear_point(r, C), tmin, tmax,
                             out);
}

// The infinite line through the ray against a triangle, with a relative edge tolerance:
// used for shell boundaries, where only an approximate location is needed.
inline bool line_triangle(const Ray& r, V3 A, V3 B, V3 C, double& t, double bary[3]) {
    const V3 e1 = B - A, e2 = C - A;
    const V3 pv = cross(r.d, e2);
    const double det = dot(e1, pv);
    if (det == 0) return false;
    const double inv = 1.0 / det;
    const V3 tv = r.o - A;
    const double u = dot(tv, pv) * inv;
    const V3 qv = cross(tv, e1);
    const double v = dot(r.d, qv) * inv;
    const double eps = 1e-9;
    if (u < -eps || v < -eps || u + v > 1 + eps) return false;
    t = dot(e2, qv) * inv;
    bary[0] = 1 - u - v;
    bary[1] = u;
    bary[2] = v;
    return true;
}

}  // namespace dispbench
