// Rigorous enclosures of a displacement over a sub-triangle of a face, and the branch and
// bound that turns them into tight per-face bounds.
//
// Iv is an interval with outward rounding: every operation rounds to nearest and then steps
// one ulp outward (std::nextafter), so the result contains the exact real result of the
// operation on any reals in the operands. A NaN (inf * 0, inf - inf) becomes the whole line.
// D2 is forward-mode differentiation over intervals: a value enclosure and enclosures of the
// two partial derivatives with respect to the sub-triangle's local coordinates (u, v), where
// beta(u, v) = beta_0 + u (beta_1 - beta_0) + v (beta_2 - beta_0), (u, v) in the unit triangle.
// A type's enclosure over a sub-triangle is the intersection of the natural extension (D2::v)
// and the mean-value form h(centroid) + grad(tau) . ((u, v) - centroid), which is second order
// near smooth extrema (where the gradient enclosure shrinks to zero with the sub-triangle).
#pragma once
#include <algorithm>
#include <cmath>
#include <vector>

#include "program.hpp"

namespace dispbench::disp {

struct Iv {
    double lo, hi;
};

inline constexpr double kInf = INFINITY;
inline Iv iv_entire() { return {-kInf, kInf}; }
// One rounding step outward: at least two ulps (|x| 2^-51); infinities and 0 stay. A result
// that rounds to exactly 0 is exact unless it underflowed (magnitude below 2^-1022): the
// enclosures are rigorous for quantities away from the underflow range, which holds for every
// scene whose coordinates and heights are above 1e-150 in magnitude or exactly 0. (Stepping
// 0 outward instead would fill the derivative terms with subnormals, each operation on which
// costs about a hundred cycles.)
inline double dn(double x) { return std::isfinite(x) ? x - std::fabs(x) * 0x1p-51 : x; }
inline double up(double x) { return std::isfinite(x) ? x + std::fabs(x) * 0x1p-51 : x; }
inline Iv iv(double x) { return {x, x}; }
inline Iv iv_sorted(double a, double b) { return a <= b ? Iv{a, b} : Iv{b, a}; }
inline Iv widen1(Iv a) {
    if (std::isnan(a.lo) || std::isnan(a.hi)) return iv_entire();
    return {dn(a.lo), up(a.hi)};
}
inline Iv hull(Iv a, Iv b) { return {std::min(a.lo, b.lo), std::max(a.hi, b.hi)}; }
inline Iv hull(Iv a, double b) { return {std::min(a.lo, b), std::max(a.hi, b)}; }
inline Iv meet(Iv a, Iv b) {
    Iv r{std::max(a.lo, b.lo), std::min(a.hi, b.hi)};
    return r.lo <= r.hi ? r : a;  // disjoint only through a bug upstream: keep the first
}
inline bool has_zero(Iv a) { return a.lo <= 0.0 && a.hi >= 0.0; }
inline double mag(Iv a) { return std::max(std::fabs(a.lo), std::fabs(a.hi)); }

inline Iv operator+(Iv a, Iv b) { return widen1({a.lo + b.lo, a.hi + b.hi}); }
inline Iv operator-(Iv a, Iv b) { return widen1({a.lo - b.hi, a.hi - b.lo}); }
inline Iv operator-(Iv a) { return {-a.hi, -a.lo}; }
inline Iv operator*(Iv a, Iv b) {
    double p[4] = {a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi};
    for (double x : p)
        if (std::isnan(x)) return iv_entire();
    return widen1({std::min({p[0], p[1], p[2], p[3]}), std::max({p[0], p[1], p[2], p[3]})});
}
inline Iv operator*(double s, Iv a) { return iv(s) * a; }
inline Iv operator+(Iv a, double s) { return a + iv(s); }
inline Iv operator/(Iv a, Iv b) {
    if (has_zero(b)) return iv_entire();
    double p[4] = {a.lo / b.lo, a.lo / b.hi, a.hi / b.lo, a.hi / b.hi};
    for (double x : p)
        if (std::isnan(x)) return iv_entire();
    return widen1({std::min({p[0], p[1], p[2], p[3]}), std::max({p[0], p[1], p[2], p[3]})});
}
// x^2 without the dependency loss of x * x.
inline Iv sqr(Iv a) {
    double l = a.lo * a.lo, h = a.hi * a.hi;
    if (has_zero(a)) return widen1({0.0, std::max(l, h)});
    return widen1(iv_sorted(l, h));
}
inline Iv iv_sqrt(Iv a) {
    if (a.hi < 0) return iv_entire();  // not reached by callers: they clamp at 0 first
    return {a.lo > 0 ? dn(std::sqrt(a.lo)) : 0.0, up(std::sqrt(a.hi))};
}
inline Iv iv_abs(Iv a) {
    if (a.lo >= 0) return a;
    if (a.hi <= 0) return -a;
    return {0.0, std::max(-a.lo, a.hi)};
}

// Value and (u, v) partials, each enclosed over the sub-triangle.
struct D2 {
    Iv v, du, dv;
};
inline D2 d2_const(double x) { return {iv(x), iv(0.0), iv(0.0)}; }
inline D2 operator+(const D2& a, const D2& b) { return {a.v + b.v, a.du + b.du, a.dv + b.dv}; }
inline D2 operator-(const D2& a, const D2& b) { return {a.v - b.v, a.du - b.du, a.dv - b.dv}; }
inline D2 operator-(const D2& a) { return {-a.v, -a.du, -a.dv}; }
inline D2 operator*(const D2& a, const D2& b) {
    return {a.v * b.v, a.du * b.v + a.v * b.du, a.dv * b.v + a.v * b.dv};
}
inline D2 operator*(double s, const D2& a) { return {s * a.v, s * a.du, s * a.dv}; }
inline D2 operator+(const D2& a, double s) { return {a.v + s, a.du, a.dv}; }
inline D2 operator/(const D2& a, const D2& b) {
    Iv q = a.v / b.v;
    return {q, (a.du - q * b.du) / b.v, (a.dv - q * b.dv) / b.v};
}
inline D2 sqr(const D2& a) {
    Iv two_a = 2.0 * a.v;
    return {sqr(a.v), two_a * a.du, two_a * a.dv};
}
// max(a, 0): Lipschitz, derivative in [0, 1] times a's.
inline D2 pos_part(const D2& a) {
    if (a.v.lo >= 0) return a;
    if (a.v.hi <= 0) return d2_const(0.0);
    return {{0.0, a.v.hi}, hull(a.du, 0.0), hull(a.dv, 0.0)};
}
inline D2 d2_sqrt(const D2& a) {
    Iv r = iv_sqrt(a.v);
    if (r.lo <= 0) return {r, iv_entire(), iv_entire()};
    Iv twice = 2.0 * r;
    return {r, a.du / twice, a.dv / twice};
}

struct DV3 {
    D2 x, y, z;
};
inline DV3 operator+(const DV3& a, const DV3& b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline DV3 operator-(const DV3& a, const DV3& b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline DV3 operator*(const D2& s, const DV3& a) { return {s * a.x, s * a.y, s * a.z}; }
inline DV3 operator*(double s, const DV3& a) { return {s * a.x, s * a.y, s * a.z}; }
inline D2 dot(const DV3& a, const DV3& b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline DV3 cross(const DV3& a, const DV3& b) {
    return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline D2 norm2(const DV3& a) { return sqr(a.x) + sqr(a.y) + sqr(a.z); }
inline DV3 dv3_const(const V3& a) { return {d2_const(a.x), d2_const(a.y), d2_const(a.z)}; }

// A sub-triangle of a face: its corners in the face's barycentrics.
struct SubTri {
    double b[3][3];  // b[k][q]: corner k, barycentric q
    int depth;
};

inline SubTri face_subtri() { return {{{1, 0, 0}, {0, 1, 0}, {0, 0, 1}}, 0}; }

inline void subtri_centroid(const SubTri& s, double c[3]) {
    for (int q = 0; q < 3; ++q) c[q] = (s.b[0][q] + s.b[1][q] + s.b[2][q]) / 3.0;
}

// The four children: three corner triangles and the inverted centre one.
inline void subtri_split(const SubTri& s, SubTri out[4]) {
    double m[3][3];  // m[k]: midpoint of the edge opposite corner k
    for (int q = 0; q < 3; ++q) {
        m[0][q] = 0.5 * (s.b[1][q] + s.b[2][q]);
        m[1][q] = 0.5 * (s.b[2][q] + s.b[0][q]);
        m[2][q] = 0.5 * (s.b[0][q] + s.b[1][q]);
    }
    auto set = [](SubTri& t, const double* a, const double* b, const double* c, int d) {
        for (int q = 0; q < 3; ++q) t.b[0][q] = a[q], t.b[1][q] = b[q], t.b[2][q] = c[q];
        t.depth = d;
    };
    set(out[0], s.b[0], m[2], m[1], s.depth + 1);
    set(out[1], m[2], s.b[1], m[0], s.depth + 1);
    set(out[2], m[1], m[0], s.b[2], s.depth + 1);
    set(out[3], m[0], m[1], m[2], s.depth + 1);
}

// Barycentric q over the sub-triangle as a D2 in its local (u, v). Corners are exact
// dyadic fractions, so the hull of the corner values is exact.
inline D2 subtri_bary(const SubTri& s, int q) {
    double a = s.b[0][q], b = s.b[1][q], c = s.b[2][q];
    return {{std::min({a, b, c}), std::max({a, b, c})}, iv(b - a), iv(c - a)};
}

// An affine function of the barycentrics (corner values f0, f1, f2) over the sub-triangle.
// The corner values are sums of three products of numbers in [0, 1] and f: each is within
// 3 * 2^-53 * sum |f| of exact, widened by 1e-15 sum |f|.
inline D2 subtri_affine(const SubTri& s, double f0, double f1, double f2) {
    double v[3];
    for (int k = 0; k < 3; ++k) v[k] = s.b[k][0] * f0 + s.b[k][1] * f1 + s.b[k][2] * f2;
    const double e = 1e-15 * (std::fabs(f0) + std::fabs(f1) + std::fabs(f2));
    auto pad = [e](Iv a) { return widen1({a.lo - e, a.hi + e}); };
    return {pad({std::min({v[0], v[1], v[2]}), std::max({v[0], v[1], v[2]})}),
            pad(iv(v[1] - v[0])), pad(iv(v[2] - v[0]))};
}
inline DV3 subtri_affine3(const SubTri& s, const V3 p[3]) {
    return {subtri_affine(s, p[0].x, p[1].x, p[2].x), subtri_affine(s, p[0].y, p[1].y, p[2].y),
            subtri_affine(s, p[0].z, p[1].z, p[2].z)};
}

// The enclosure of h over the sub-triangle from a D2 evaluation and the value at the centroid:
// the natural extension met with the mean-value form. Over the unit triangle the offsets from
// the centroid (1/3, 1/3) are at most those of its vertices, where a linear function peaks.
inline Iv enclose(const D2& h, double h_centroid) {
    static constexpr double du[3] = {-1.0 / 3, 2.0 / 3, -1.0 / 3};
    static constexpr double dv[3] = {-1.0 / 3, -1.0 / 3, 2.0 / 3};
    double lo = 0.0, hi = 0.0;
    for (int k = 0; k < 3; ++k) {
        Iv t = h.du * iv(du[k]) + h.dv * iv(dv[k]);
        lo = std::min(lo, t.lo);
        hi = std::max(hi, t.hi);
    }
    // The centroid value is the evaluator's double: allow it a few ulps of rounding.
    double slack = 1e-14 * std::fabs(h_centroid);
    Iv mvf = widen1({h_centroid - slack + lo, h_centroid + slack + hi});
    if (std::isnan(mvf.lo) || std::isnan(mvf.hi)) mvf = iv_entire();
    return meet(h.v, mvf);
}

// Branch and bound: the union over a partition of the face into sub-triangles of rigorous
// enclosures `box(sub)`, refined best first (largest excess over the sampled extremes first)
// while some enclosure reaches more than `rel_tol` of the sampled range beyond the sampled
// extremes (`point(bary)`, the evaluator itself, at a seed grid and at every split centroid).
// Every leaf is a true bound over its piece, so the result is conservative whatever the
// budget; the budget and depth only limit how tight it gets. The sampled extremes are attained
// values, so where the refinement completes the result is at most 2 rel_tol of the sampled
// range wider than the true range.
struct RefineOptions {
    double rel_tol = 0.005;
    int max_boxes = 4000;
    int max_depth = 24;
    int seed_level = 8;  // the sample grid that seeds the extremes
};

template <class Point, class Box>
Interval refine_bound(Point&& point, Box&& box, const RefineOptions& opt = {},
                      Interval* sampled = nullptr) {
    double smin = kInf, smax = -kInf;
    const int M = opt.seed_level;
    for (int i = 0; i <= M; ++i)
        for (int j = 0; i + j <= M; ++j) {
            double b[3] = {double(i) / M, double(j) / M, double(M - i - j) / M};
            double h = point(b);
            smin = std::min(smin, h);
            smax = std::max(smax, h);
        }
    struct Item {
        double excess;
        SubTri s;
        Iv r;
        bool operator<(const Item& o) const { return excess < o.excess; }
    };
    auto excess = [&](Iv r) { return std::max({r.hi - smax, smin - r.lo, 0.0}); };
    std::vector<Item> heap;
    // A parent's enclosure holds over its children too: each child keeps the tighter of both.
    auto push = [&](const SubTri& s, Iv parent) {
        Iv r = meet(box(s), parent);
        heap.push_back({excess(r), s, r});
        std::push_heap(heap.begin(), heap.end());
    };
    push(face_subtri(), iv_entire());
    double lo = kInf, hi = -kInf;
    int boxes = 1;
    while (!heap.empty() && boxes < opt.max_boxes) {
        std::pop_heap(heap.begin(), heap.end());
        Item it = heap.back();
        heap.pop_back();
        const double tol = opt.rel_tol * (smax - smin);
        if (excess(it.r) <= tol || it.s.depth >= opt.max_depth) {
            // Extremes only grow, so stale keys overstate: a leaf, refined no further.
            lo = std::min(lo, it.r.lo);
            hi = std::max(hi, it.r.hi);
            if (it.excess <= tol) break;  // the largest key is small: so are all the others
            continue;
        }
        // Sample the centroid (it moves the extremes toward the true ones), then split.
        double c[3];
        subtri_centroid(it.s, c);
        double h = point(c);
        smin = std::min(smin, h);
        smax = std::max(smax, h);
        SubTri kids[4];
        subtri_split(it.s, kids);
        for (const SubTri& k : kids) push(k, it.r);
        boxes += 4;
    }
    for (const Item& it : heap) lo = std::min(lo, it.r.lo), hi = std::max(hi, it.r.hi);
    if (sampled) *sampled = {smin, smax};
    return {std::min(lo, smin), std::max(hi, smax)};
}

// The extremes of the level-M grid widened by the largest change between neighbouring
// samples: an estimate, not a proof (a function may peak between samples by more than a
// step). Used only where the enclosures do not converge within the budget (see face_bound).
template <class Point>
Interval sampled_bound(Point&& point, int M = 24) {
    double lo = kInf, hi = -kInf, step = 0.0;
    std::vector<double> prev_row(size_t(M) + 1);  // sized by M: no fixed limit
    for (int i = 0; i <= M; ++i) {
        double left = NAN;
        for (int j = 0; j + i <= M; ++j) {
            double b[3] = {double(i) / M, double(j) / M, double(M - i - j) / M};
            double v = point(b);
            lo = std::min(lo, v);
            hi = std::max(hi, v);
            if (j > 0) step = std::max(step, std::fabs(v - left));
            if (i > 0) step = std::max(step, std::fabs(v - prev_row[size_t(j)]));
            left = v;
            prev_row[size_t(j)] = v;
        }
    }
    return {lo - step, hi + step};
}

}  // namespace dispbench::disp
