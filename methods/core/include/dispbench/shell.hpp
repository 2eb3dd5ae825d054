// The bounding shell of one displaced base triangle: two flat caps at h_lo and h_hi and three
// bilinear side patches swept by the edges along their interpolated normals. The ray's line
// against the shell gives the intervals in which it is inside, and the barycentrics of each
// interval's entry and exit, from which the walk starts (no cubic point location needed).
#pragma once
#include <algorithm>
#include <cmath>

#include "ray.hpp"

namespace dispbench {

struct ShellTri {
    V3 p[3], n[3];
    double h_lo, h_hi;
};

struct Crossing {
    double t;
    double bary[3];
};

struct ShellIntervals {
    int count = 0;            // number of intervals
    Crossing in[4], out[4];   // entry and exit of each, in ray order
};

// Real roots of A u^2 + B u + C = 0 in [0, 1] (with a small tolerance), returned count.
inline int roots01(double A, double B, double C, double u[2]) {
    const double tol = 1e-12;
    int n = 0;
    double scale = std::fabs(A) + std::fabs(B) + std::fabs(C);
    if (scale == 0) return 0;
    if (std::fabs(A) <= 1e-14 * scale) {
        if (B != 0) u[n++] = -C / B;
    } else {
        double disc = B * B - 4 * A * C;
        if (disc < 0) return 0;
        double s = std::sqrt(disc);
        double q = -0.5 * (B + std::copysign(s, B));  // cancellation-free pair of roots
        u[n++] = q / A;
        if (q != 0) u[n++] = C / q;
    }
    int m = 0;
    for (int i = 0; i < n; ++i)
        if (u[i] >= -tol && u[i] <= 1 + tol) u[m++] = std::clamp(u[i], 0.0, 1.0);
    return m;
}

// The line against the side patch over edge (a, b): points P(u) + h n(u), h in [h_lo, h_hi].
// The line meets the ruling at u where the side test n(u) . (d x (P(u) - o)) vanishes, a
// quadratic in u; then h and t follow from the two coplanar lines.
inline int line_side(const Ray& r, const ShellTri& s, int a, int b, Crossing out[2]) {
    const V3 q0 = s.p[a] - r.o, dp = s.p[b] - s.p[a], dn = s.n[b] - s.n[a];
    const V3 e0 = cross(r.d, q0), e1 = cross(r.d, dp);
    double u[2];
    int nr = roots01(dot(dn, e1), dot(s.n[a], e1) + dot(dn, e0), dot(s.n[a], e0), u);
    int m = 0;
    for (int i = 0; i < nr; ++i) {
        const V3 P = s.p[a] + u[i] * dp, n = s.n[a] + u[i] * dn;
        const V3 nxd = cross(n, r.d);
        const double den = dot(nxd, nxd);
        if (den == 0) continue;  // the line runs along the ruling: the caps decide
        const V3 w = r.o - P;
        const double h = dot(cross(w, r.d), nxd) / den;
        const double t = dot(cross(-w, n), cross(r.d, n)) / den;
        const double slack = 1e-9 * (s.h_hi - s.h_lo);
        if (h < s.h_lo - slack || h > s.h_hi + slack) continue;
        Crossing& c = out[m++];
        c.t = t;
        c.bary[a] = 1 - u[i];
        c.bary[b] = u[i];
        c.bary[3 - a - b] = 0;
    }
    return m;
}

// All shell crossings of the ray's line, paired into inside intervals in ray order.
inline ShellIntervals line_shell(const Ray& r, const ShellTri& s) {
    Crossing c[10];
    int n = 0;
    for (double h : {s.h_lo, s.h_hi}) {
        double t, bary[3];
        if (line_triangle(r, s.p[0] + h * s.n[0], s.p[1] + h * s.n[1], s.p[2] + h * s.n[2], t,
                          bary)) {
            c[n].t = t;
            for (int q = 0; q < 3; ++q) c[n].bary[q] = bary[q];
            ++n;
        }
    }
    n += line_side(r, s, 0, 1, c + n);
    n += line_side(r, s, 1, 2, c + n);
    n += line_side(r, s, 2, 0, c + n);
    std::sort(c, c + n, [](const Crossing& x, const Crossing& y) { return x.t < y.t; });
    // A crossing through a rim (cap edge) is found on both the cap and the side: keep one.
    int m = 0;
    for (int i = 0; i < n; ++i) {
        if (m > 0 && std::fabs(c[i].t - c[m - 1].t) <= 1e-10 * std::fabs(c[i].t)) continue;
        c[m++] = c[i];
    }
    n = m;
    ShellIntervals iv;
    if (n == 0) return iv;
    if (n % 2 == 1 || n > 8) {
        // An odd count means a tangency or a crossing counted on two boundaries: be
        // conservative and take one interval from the first to the last crossing.
        iv.count = 1;
        iv.in[0] = c[0];
        iv.out[0] = c[n - 1];
        return iv;
    }
    for (int i = 0; i + 1 < n; i += 2) {
        iv.in[iv.count] = c[i];
        iv.out[iv.count] = c[i + 1];
        ++iv.count;
    }
    return iv;
}

}  // namespace dispbench
