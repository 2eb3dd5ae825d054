// Small double-precision 3-vector used by every kernel.
//
// Precision (deliberate): all geometry in the kernels is double. The walk's side tests and the
// micro-triangle tests must take the same decision from both sides of a wall, cells shrink to
// 1e-4 of a base triangle at N = 3162, and terrain coordinates reach kilometres; float would
// leave too few bits for both. Inputs of any real dtype are converted once to double.
#pragma once
#include <cmath>
#include <cstdint>

namespace dispbench {

struct V3 {
    double x = 0, y = 0, z = 0;
    V3() = default;
    constexpr V3(double a, double b, double c) : x(a), y(b), z(c) {}
    double operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
};

inline V3 operator+(V3 a, V3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline V3 operator-(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline V3 operator-(V3 a) { return {-a.x, -a.y, -a.z}; }
inline V3 operator*(double s, V3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline V3 operator*(V3 a, double s) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline V3 cross(V3 a, V3 b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double length(V3 a) { return std::sqrt(dot(a, a)); }
inline V3 normalize(V3 a) {
    double l = length(a);
    return l > 0 ? (1.0 / l) * a : a;
}
inline V3 vmin(V3 a, V3 b) { return {std::fmin(a.x, b.x), std::fmin(a.y, b.y), std::fmin(a.z, b.z)}; }
inline V3 vmax(V3 a, V3 b) { return {std::fmax(a.x, b.x), std::fmax(a.y, b.y), std::fmax(a.z, b.z)}; }

inline V3 load3(const double* p) { return {p[0], p[1], p[2]}; }

}  // namespace dispbench
