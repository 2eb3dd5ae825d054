// {"type": "noise", "amplitude", "frequency", "octaves", "lacunarity", "gain", "seed",
// "turbulence"}: Perlin's improved gradient noise (2002) summed over octaves at the BASE point P,
//   h = amplitude * sum_o gain^o * n(frequency * lacunarity^o * P + shift_o)      (fBm)
// with |n| in place of n for turbulence. P is a 3-D point, so h is continuous across faces.
//
// Parameters (laid out by dispbench.datasets.displacement): amplitude, frequency, octaves,
// lacunarity, gain, turbulence (0/1), then the 256-entry permutation table built from the seed
// in Python with a fixed integer hash (splitmix64 + Fisher-Yates), identical on every platform.
//
// Bounds. Per octave the noise value n lies in [-kNoiseRange, kNoiseRange] = [-3/2, 3/2]:
// n = sum_c w_c g_c.d_c over the 8 lattice corners with fade weights w_c >= 0, sum w_c = 1,
// gradients with two components +-1 and one 0, so |g.d| <= sum_i |d_i|, and for each axis
// sum_c w_c |d_ci| = (1 - s(u)) u + s(u) (1 - u) = 1/2 - (u - 1/2)(2 s(u) - 1) <= 1/2 (s is the
// fade, s(u) - 1/2 has the sign of u - 1/2): hence |n| <= 3 * 1/2. (The attained maximum is
// about 1.04; 3/2 is what we can prove cheaply.)
// Lipschitz constant: d n / d x_i = s'(u_i) sum_pairs W'(g1.d1 - g0.d0) + sum_c w_c g_ci, where
// the pairs are corners differing in axis i, W' their weight over the other two axes; with the
// same per-axis sums as above |sum_pairs W'(|g1.d1| + |g0.d0|)| <= (1-u) + u + 2 = 3 and
// max s' = 30/16, so |d n / d x_i| <= 3 * 1.875 + 1 = 6.625 and |grad n| <= sqrt(3) * 6.625
// < kNoiseLipschitz = 11.5 (in noise-lattice units).
// Second derivatives: the quintic fade makes n C^2; with |s''| <= 60 max t(1-t)(1-2t) = 5.774
// and the same sums, |H_ii| <= 2*5.774*2 + 2*3.75 = 30.6 and |H_ij| <= 4*1.875^2*2 + 2*3.75 =
// 35.7, so every second directional derivative is <= the max row sum 102 = kNoiseHessian.
// Enclosure over a sub-triangle tau with longest world edge l (noise_box): per octave, the
// linear interpolant of the corner values is within m = min(L l / sqrt(3), H l^2 / 6) of the
// octave (for a C^2 f on a triangle, f(x) - I f(x) = -1/2 sum_k lambda_k (x_k - x)^T H (x_k - x)
// and sum_k lambda_k |x_k - x|^2 <= l^2 / 3; with only the Lipschitz bound, Jensen gives
// sum_k lambda_k |x_k - x| <= l / sqrt(3)); each octave is also within [-1.5, 1.5]. Octaves
// whose interpolation bound beats the global one are bounded jointly: the weighted sum of
// their corner values, widened by the sum of |weight| m (tighter than adding per-octave
// ranges, whose extremes fall at different places). For turbulence an octave joins only where
// its enclosure has one sign, so |n| = +-n is C^2 there; otherwise its |.| interval is added.
// The face's branch and bound (interval.hpp) refines tau where it matters.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "program.hpp"

namespace dispbench::disp {

inline constexpr double kNoiseRange = 1.5;
inline constexpr double kNoiseLipschitz = 11.5;
inline constexpr double kNoiseHessian = 102.0;
inline constexpr int kNoisePermOffset = 6;  // first permutation entry in the node's parameters

struct NoiseParams {
    double amplitude, frequency, lacunarity, gain;
    int octaves;
    bool turbulence;
    const double* perm;  // 256 entries, each an integer 0..255 stored as a double
};

inline NoiseParams noise_params(const DispProgram& prog, int node) {
    const double* q = prog.par(node);
    return {q[0], q[1], q[3], q[4], int(q[2]), q[5] != 0.0, q + kNoisePermOffset};
}

inline double noise_fade(double t) { return t * t * t * (t * (t * 6.0 - 15.0) + 10.0); }

inline double noise_lerp(double t, double a, double b) { return a + t * (b - a); }

// Perlin's 12 cube-edge gradients (and 4 repeats), (+-1, +-1, 0) in some order: hash h picks
// u = h < 8 ? x : y, v = h < 4 ? y : (h == 12 || h == 14 ? x : z), negated by bits 0 and 1.
// The choices are table lookups rather than branches: the hash is random, so branches on it
// mispredict about half the time (9 per octave, the largest cost of the noise). Multiplying by
// +-1.0 is exact and gives -u bitwise, so the values are those of the branches.
inline constexpr int8_t kGradU[16] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1};
inline constexpr int8_t kGradV[16] = {1, 1, 1, 1, 2, 2, 2, 2, 2, 2, 2, 2, 0, 2, 0, 2};
inline constexpr double kGradSignU[16] = {1, -1, 1, -1, 1, -1, 1, -1, 1, -1, 1, -1, 1, -1, 1, -1};
inline constexpr double kGradSignV[16] = {1, 1, -1, -1, 1, 1, -1, -1, 1, 1, -1, -1, 1, 1, -1, -1};

inline double noise_grad(int hash, double x, double y, double z) {
    const int h = hash & 15;
    const double c[3] = {x, y, z};
    return kGradSignU[h] * c[kGradU[h]] + kGradSignV[h] * c[kGradV[h]];
}

// std::floor(x) and its integer without the libm call (a call clobbers every xmm register, so
// the octave's live values are spilled around each of its three floors). Exact: truncation is
// exact below 2^52, one step down for negative non-integers, and copysign keeps floor(-0.0) =
// -0.0; std::floor beyond 2^52 (already integers) and for NaN.
inline double noise_floor(double x, int64_t& i) {
    if (!(std::fabs(x) < 0x1p52)) {
        const double f = std::floor(x);
        i = int64_t(f);
        return f;
    }
    int64_t t = int64_t(x);
    t -= double(t) > x;
    i = t;
    return std::copysign(double(t), x);
}

// Improved Perlin noise at (x, y, z); the lattice repeats every 256 units.
inline double perlin3(const double* perm, double x, double y, double z) {
    auto p = [perm](int i) { return int(perm[i & 255]); };
    int64_t ix, iy, iz;
    const double fx = noise_floor(x, ix), fy = noise_floor(y, iy), fz = noise_floor(z, iz);
    int X = int(ix & 255), Y = int(iy & 255), Z = int(iz & 255);
    x -= fx;
    y -= fy;
    z -= fz;
    double u = noise_fade(x), v = noise_fade(y), w = noise_fade(z);
    int A = p(X) + Y, AA = p(A) + Z, AB = p(A + 1) + Z;
    int B = p(X + 1) + Y, BA = p(B) + Z, BB = p(B + 1) + Z;
    return noise_lerp(
        w,
        noise_lerp(v, noise_lerp(u, noise_grad(p(AA), x, y, z), noise_grad(p(BA), x - 1, y, z)),
                   noise_lerp(u, noise_grad(p(AB), x, y - 1, z), noise_grad(p(BB), x - 1, y - 1, z))),
        noise_lerp(v,
                   noise_lerp(u, noise_grad(p(AA + 1), x, y, z - 1),
                              noise_grad(p(BA + 1), x - 1, y, z - 1)),
                   noise_lerp(u, noise_grad(p(AB + 1), x, y - 1, z - 1),
                              noise_grad(p(BB + 1), x - 1, y - 1, z - 1))));
}

// Octave o's lattice is shifted so that the octaves do not all vanish at the same points.
inline V3 noise_shift(int o) { return V3(o * 31.7, o * 17.3, o * 11.9); }

// The raw value of octave o (before |.| and its weight) at point P.
inline double noise_octave(const NoiseParams& np, int o, double freq, const V3& P) {
    V3 x = freq * P + noise_shift(o);
    return perlin3(np.perm, x.x, x.y, x.z);
}

inline double noise_eval(const DispProgram& prog, int node, const EvalPoint& e) {
    NoiseParams np = noise_params(prog, node);
    double sum = 0.0, weight = 1.0, freq = np.frequency;
    for (int o = 0; o < np.octaves; ++o) {
        double n = noise_octave(np, o, freq, e.P);
        sum += weight * (np.turbulence ? std::fabs(n) : n);
        weight *= np.gain;
        freq *= np.lacunarity;
    }
    return np.amplitude * sum;
}

// The whole-face bound (the enclosure at the root of the branch and bound, met with
// noise_box's): per octave and face the range is the intersection of the global range, a
// Lipschitz box around the value at the centroid (radius = farthest vertex), and the extremes
// of a level-M sample grid (M = 4, 8 or 16) widened by min(L l, H l^2 / 2), l = longest edge /
// M; octaves smooth at the face's scale are bounded jointly on the level-16 grid. Each is a
// true bound, so their intersection is one.

// Range of one octave's raw noise over the triangle: the extremes of the level-M sample grid
// widened by the margin for micro-cells of longest edge `cell`.
inline Interval noise_octave_samples(const NoiseParams& np, int o, double freq, const TriCtx& tri,
                                     int M) {
    double lo = INFINITY, hi = -INFINITY;
    for (int i = 0; i <= M; ++i)
        for (int j = 0; i + j <= M; ++j) {
            V3 P = (double(i) / M) * tri.p[0] + (double(j) / M) * tri.p[1] +
                   (double(M - i - j) / M) * tri.p[2];
            double v = noise_octave(np, o, freq, P);
            lo = std::min(lo, v);
            hi = std::max(hi, v);
        }
    return {lo, hi};
}

// Joint range of the weighted sum of octaves [o0, o1) over the triangle, from the level-kJoint
// grid: each octave lies within m_o of its linear interpolant on every micro-cell (|n - I n| <=
// min(L l, H l^2 / 2)), so the fBm sum is within sum |s_o| m_o of the interpolated total. For
// turbulence (weights >= 0) |n| <= I|n| + m gives the upper side; the lower side is taken per
// micro-cell: an octave whose three corner values share a sign stays above min|n| - m there.
// Tighter than adding per-octave ranges, whose extremes fall at different places.
inline constexpr int kJoint = 16;
inline Interval noise_joint(const NoiseParams& np, int o0, int o1, double freq0, double weight0,
                            const TriCtx& tri, double edge) {
    constexpr int M = kJoint, NP = (M + 1) * (M + 2) / 2;
    constexpr int kMaxOctaves = 24;  // the spec's limit (datasets/displacement.py)
    if (o1 - o0 > kMaxOctaves) return {-INFINITY, INFINITY};  // never: guards the arrays
    auto id = [](int i, int j) { return i * (2 * M + 3 - i) / 2 + j; };
    double raw[kMaxOctaves][NP];
    double total[NP] = {};
    double mg[kMaxOctaves], sw[kMaxOctaves];
    double msum = 0.0, freq = freq0, weight = weight0;
    const double cell = edge / M;
    for (int o = o0; o < o1; ++o) {
        int q = o - o0;
        double L = kNoiseLipschitz * freq;
        mg[q] = std::min(L * cell, 0.5 * kNoiseHessian * freq * freq * cell * cell);
        sw[q] = np.amplitude * weight;
        msum += std::fabs(sw[q]) * mg[q];
        for (int i = 0; i <= M; ++i)
            for (int j = 0; i + j <= M; ++j) {
                V3 P = (double(i) / M) * tri.p[0] + (double(j) / M) * tri.p[1] +
                       (double(M - i - j) / M) * tri.p[2];
                double v = noise_octave(np, o, freq, P);
                raw[q][id(i, j)] = v;
                total[id(i, j)] += sw[q] * (np.turbulence ? std::fabs(v) : v);
            }
        weight *= np.gain;
        freq *= np.lacunarity;
    }
    double tlo = INFINITY, thi = -INFINITY;
    for (int k = 0; k < NP; ++k) tlo = std::min(tlo, total[k]), thi = std::max(thi, total[k]);
    if (!np.turbulence) return {tlo - msum, thi + msum};
    // Turbulence, lower side: the minimum over micro-cells (lower and upper) of the cell bound.
    double lo = INFINITY;
    auto cell_lo = [&](int a, int b, int c) {
        double sum = 0.0;
        for (int q = 0; q < o1 - o0; ++q) {
            double va = raw[q][a], vb = raw[q][b], vc = raw[q][c];
            bool same = (va > 0 && vb > 0 && vc > 0) || (va < 0 && vb < 0 && vc < 0);
            double m = std::min({std::fabs(va), std::fabs(vb), std::fabs(vc)}) - mg[q];
            if (same && m > 0) sum += sw[q] * m;
        }
        lo = std::min(lo, sum);
    };
    for (int i = 0; i < M; ++i)
        for (int j = 0; i + j < M; ++j) {
            cell_lo(id(i + 1, j), id(i, j + 1), id(i, j));
            if (i + j < M - 1) cell_lo(id(i, j + 1), id(i + 1, j), id(i + 1, j + 1));
        }
    return {lo, thi + msum};
}

inline Interval noise_bound_face(const DispProgram& prog, int node, const TriCtx& tri) {
    NoiseParams np = noise_params(prog, node);
    V3 cen = (1.0 / 3.0) * (tri.p[0] + tri.p[1] + tri.p[2]);
    double rad = 0.0, edge = 0.0;
    for (int c = 0; c < 3; ++c) {
        rad = std::max(rad, length(tri.p[c] - cen));
        edge = std::max(edge, length(tri.p[(c + 1) % 3] - tri.p[c]));
    }
    // Octaves [0, smooth_end) are smooth at the triangle's scale: their joint range is tight.
    double lo = 0.0, hi = 0.0, weight = 1.0, freq = np.frequency;
    double lo_smooth = 0.0, hi_smooth = 0.0;
    int smooth_end = 0;
    bool joint_ok = !np.turbulence || (np.amplitude >= 0 && np.gain >= 0);
    for (int o = 0; o < np.octaves; ++o) {
        // Range of the raw octave over the triangle: global, centroid box, sample box.
        double L = kNoiseLipschitz * freq;
        double vc = noise_octave(np, o, freq, cen);
        double olo = std::max(-kNoiseRange, vc - L * rad), ohi = std::min(kNoiseRange, vc + L * rad);
        // The coarsest sample grid (of 4, 8, 16) whose margin is small against the global
        // range; none when even the finest cannot beat the boxes above.
        auto margin = [&](int M) {
            double cell = edge / M;
            return std::min(L * cell, 0.5 * kNoiseHessian * freq * freq * cell * cell);
        };
        int M = 4;
        while (M < 16 && margin(M) > 0.05 * kNoiseRange) M *= 2;
        double mg = margin(M);
        if (2.0 * mg < ohi - olo) {
            Interval sm = noise_octave_samples(np, o, freq, tri, M);
            olo = std::max(olo, sm.lo - mg);
            ohi = std::min(ohi, sm.hi + mg);
        }
        if (np.turbulence) {
            double a = std::fabs(olo), b = std::fabs(ohi);
            double tlo = (olo <= 0.0 && ohi >= 0.0) ? 0.0 : std::min(a, b);
            olo = tlo;
            ohi = std::max(a, b);
        }
        // Weight this octave's range by its (possibly negative) coefficient.
        double s = np.amplitude * weight;
        double wlo = std::min(s * olo, s * ohi), whi = std::max(s * olo, s * ohi);
        if (joint_ok && smooth_end == o && margin(kJoint) < 0.1) {
            lo_smooth += wlo, hi_smooth += whi;
            smooth_end = o + 1;
        } else {
            lo += wlo, hi += whi;
        }
        weight *= np.gain;
        freq *= np.lacunarity;
    }
    if (smooth_end >= 2) {
        Interval j = noise_joint(np, 0, smooth_end, np.frequency, 1.0, tri, edge);
        lo_smooth = std::max(lo_smooth, j.lo);
        hi_smooth = std::min(hi_smooth, j.hi);
    }
    return {lo + lo_smooth, hi + hi_smooth};
}

inline Iv noise_box(const DispProgram& prog, int node, const TriCtx& tri, const SubTri& st) {
    NoiseParams np = noise_params(prog, node);
    V3 X[3];
    for (int k = 0; k < 3; ++k)
        X[k] = st.b[k][0] * tri.p[0] + st.b[k][1] * tri.p[1] + st.b[k][2] * tri.p[2];
    double l = std::max({length(X[1] - X[0]), length(X[2] - X[1]), length(X[0] - X[2])});
    double J[3] = {0.0, 0.0, 0.0};
    double sabs = 0.0;       // sum of |weight|, for the rounding slack
    double jm = 0.0;         // joint margin: sum of |weight| m over the joint octaves
    Iv rest = iv(0.0);       // the other octaves' weighted ranges
    Iv per = iv(0.0);        // every octave's weighted range (a second, independent bound)
    double weight = 1.0, freq = np.frequency;
    for (int o = 0; o < np.octaves; ++o) {
        double v[3];
        for (int k = 0; k < 3; ++k) v[k] = noise_octave(np, o, freq, X[k]);
        double m = std::min(kNoiseLipschitz * freq * l * 0.5773502691896258,
                            kNoiseHessian * freq * freq * l * l / 6.0);
        m = up(m * (1.0 + 1e-12));
        Iv oct = meet({dn(std::min({v[0], v[1], v[2]}) - m), up(std::max({v[0], v[1], v[2]}) + m)},
                      {-kNoiseRange, kNoiseRange});
        const double s = np.amplitude * weight;
        sabs += std::fabs(s);
        double sign = 0.0;  // +-1: joins the joint sum as sign * n
        if (!np.turbulence) sign = m < kNoiseRange ? 1.0 : 0.0;
        else if (oct.lo > 0) sign = 1.0;
        else if (oct.hi < 0) sign = -1.0;
        Iv w = np.turbulence ? iv_abs(oct) : oct;
        per = per + iv(s) * w;
        if (sign != 0.0) {
            for (int k = 0; k < 3; ++k) J[k] += s * sign * v[k];
            jm += std::fabs(s) * m;
        } else {
            rest = rest + iv(s) * w;
        }
        weight *= np.gain;
        freq *= np.lacunarity;
    }
    // The corner sums carry up to one rounding per octave.
    jm = up(jm + 1e-15 * np.octaves * kNoiseRange * sabs);
    Iv joint{dn(std::min({J[0], J[1], J[2]}) - jm), up(std::max({J[0], J[1], J[2]}) + jm)};
    Iv r = meet(joint + rest, per);
    if (st.depth == 0) {
        Interval f = noise_bound_face(prog, node, tri);
        r = meet(r, {f.lo, f.hi});
    }
    return r;
}

}  // namespace dispbench::disp
