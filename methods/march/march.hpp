// Strategy C, a fair fixed-step ray march (docs/algorithm.md, section 5). Per base triangle
// whose shell the ray's line crosses (the same BVH and shell intervals as `direct`), sample t
// with a fixed step inside each inside interval only, map each sample x to shell coordinates
// (a, b, c, h_x), and find the first sign change of g = h_x - h(a, b, c), where h is the
// CONTINUOUS displacement: the march approximates the limit surface, not the level-N one.
//
// Point location (x -> a, b, c, h_x): x lies on the flat triangle with corners p_i + h n_i iff
//   f(h) = det(e1(h), e2(h), x - q0(h)) = 0,  e1 = (p1 - p0) + h (n1 - n0), e2 likewise,
// a cubic in h whose coefficients are linear in t along the ray (precomputed once per face and
// ray, so a sample costs three multiply-adds before the solve). It is solved by Newton (not the
// closed-form cubic: the root we want is the one in [h_lo, h_hi], and a warm start is a step
// away from it), started from the previous sample's h extrapolated along dh_x/dt, and accepted
// once the quadratic error estimate is below tolerance inside the bracket (one to three
// iterations). If that fails, the fallback is Newton safeguarded by the bracket [h_lo, h_hi]
// (+ a small margin), where f changes sign for every point of the shell: a step that leaves the
// bracket is replaced by bisection, so the solve always converges. Samples outside the bracket
// (possible only in line_shell's conservative one-interval fallback) get unguarded Newton and
// are counted; hits found there are rejected by the domain check below. With h known, (b, c)
// solve the 3x2 system x - q0 = b e1 + c e2 exactly by cross products.
//
// Fairness: per-triangle shells with per-face bounds, samples only inside each interval
// clipped to [t_min, t_best], the first sample at the interval entry, the last at its exit
// (a crossing anywhere in the interval brackets between two samples), early exit when a
// nearer hit is known. The step is one level-N cell width: the face's mean edge / N[f].
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "dispbench/hit.hpp"
#include "dispbench/shell_scene.hpp"

namespace dispbench {

struct MarchParams {
    double step = 0;     // world length of a step; <= 0: the face's mean edge length / N[f]
    int refine = 8;      // bracketed secant (Illinois) iterations after a sign change
    bool jitter = false; // offset each ray's first step by a seeded hash in (0, 1]
    uint64_t seed = 0;
};

// The normal is the limit surface's unit normal (finite differences).
struct MarchHit : SurfaceHit {
    int32_t steps = 0;   // march samples (the fixed steps, entry and exit included)
    int32_t evals = 0;   // all displacement evaluations: steps + refinement + normal stencil
    int32_t shells = 0;  // shell intervals entered
};

// Bounded work: at most this many samples per inside interval. A step that would take more
// (a tiny user step, an absurdly thick shell) is lengthened to interval / kMaxSteps, and the
// interval counted in MarchStats::capped, so a march is never silently unbounded nor
// silently coarser. At the default step (one level-N cell) an interval takes ~N samples.
inline constexpr int64_t kMaxSteps = int64_t(1) << 20;

struct MarchStats {
    int64_t capped = 0;       // intervals whose step was lengthened to respect kMaxSteps
    int64_t fallbacks = 0;    // solves where the fast Newton path failed (safeguarded instead)
    int64_t unbracketed = 0;  // samples whose h was not bracketed by the face's bounds
    int64_t rejected = 0;     // sign changes outside the face's domain (bary < 0 or h out)
};

// Deterministic per-ray jitter in (0, 1]: splitmix64 of (seed, ray index); no shared state.
inline double march_jitter(uint64_t seed, uint64_t ray) {
    uint64_t z = ray + 0x9E3779B97F4A7C15ull * (seed + 1);
    for (int i = 0; i < 2; ++i) {
        z += 0x9E3779B97F4A7C15ull;
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        z ^= z >> 31;
    }
    return double((z >> 11) + 1) * 0x1.0p-53;
}

namespace detail {

struct ShellCoord {
    double bary[3];
    double h;
};

// Shell coordinates of the points o + t d of one ray in one face's shell.
struct ShellMap {
    V3 o, d, p0, n0, E1, E2, D1, D2, C0, C1, C2;
    double k0a, k0b, k1a, k1b, k2a, k2b, k3;  // f(h) = k0 + k1 h + k2 h^2 + k3 h^3, k = a + b t
    double lo, hi, tol;                      // Newton bracket and step tolerance in h

    void init(const Ray& r, const ShellTri& s) {
        o = r.o, d = r.d, p0 = s.p[0], n0 = s.n[0];
        E1 = s.p[1] - s.p[0], E2 = s.p[2] - s.p[0];
        D1 = s.n[1] - s.n[0], D2 = s.n[2] - s.n[0];
        // cross(e1(h), e2(h)) = C0 + h C1 + h^2 C2 (bilinear).
        C0 = cross(E1, E2);
        C1 = cross(E1, D2) + cross(D1, E2);
        C2 = cross(D1, D2);
        const V3 W0 = o - p0;  // x - p0 = W0 + t d
        k0a = dot(C0, W0), k0b = dot(C0, d);
        k1a = dot(C1, W0) - dot(C0, n0), k1b = dot(C1, d);
        k2a = dot(C2, W0) - dot(C1, n0), k2b = dot(C2, d);
        k3 = -dot(C2, n0);
        const double span = s.h_hi - s.h_lo;
        lo = s.h_lo - 1e-6 * span;
        hi = s.h_hi + 1e-6 * span;
        tol = 1e-13 * (span + std::fabs(s.h_lo) + std::fabs(s.h_hi));
    }

    // Widens the bracket by a world length (the padded interval ends may step past a cap).
    void widen(double w) {
        lo -= w;
        hi += w;
    }

    // Shell coordinates of o + t d, Newton from h_guess (safeguarded when bracketed).
    ShellCoord at(double t, double h_guess, MarchStats& st) const {
        const double k0 = k0a + k0b * t, k1 = k1a + k1b * t, k2 = k2a + k2b * t;
        auto f = [&](double h) { return k0 + h * (k1 + h * (k2 + h * k3)); };
        auto df = [&](double h) { return k1 + h * (2 * k2 + 3 * h * k3); };
        double h = std::clamp(h_guess, lo, hi);
        // Fast path: Newton from the warm start projected onto the bracket (an entry on a cap
        // has its root at the bracket's end, where a free step would overshoot), accepted once
        // the quadratic error estimate |f''/(2 f')| dh^2 of an unprojected update is below
        // tol. Measured on the icosphere's camera rays: 1.2-3.1 iterations per solve (fewer
        // at higher N); the divisions on this dependency chain are the cost of a sample.
        int pinned = 0;
        for (int it = 0; it < 8 && pinned < 2; ++it) {
            const double d1 = df(h);
            if (d1 == 0) break;
            const double dh = f(h) / d1;
            const double hn = h - dh;
            if (!(hn >= lo && hn <= hi)) {
                h = std::clamp(hn, lo, hi);  // NaN-free: d1 != 0 and f finite
                ++pinned;
                continue;
            }
            pinned = 0;
            h = hn;
            const double d2 = 2 * k2 + 6 * k3 * h;
            if (std::fabs(dh) <= tol || std::fabs(0.5 * d2 / d1) * dh * dh <= tol)
                return coord(t, h);
        }
        ++st.fallbacks;
        h = std::clamp(h_guess, lo, hi);
        double a = lo, b = hi, fa = f(a), fb = f(b);
        if ((fa > 0) != (fb > 0) || fa == 0 || fb == 0) {
            // Safeguarded Newton: keep [a, b] around the root, bisect when Newton leaves it.
            for (int it = 0; it < 60; ++it) {
                const double fh = f(h);
                if (fh == 0) break;
                if ((fh > 0) == (fa > 0)) a = h, fa = fh; else b = h;
                const double dh = df(h);
                double hn = (dh != 0) ? h - fh / dh : 0.5 * (a + b);
                if (!(hn > std::min(a, b) && hn < std::max(a, b))) hn = 0.5 * (a + b);
                const bool done = std::fabs(hn - h) <= tol;
                h = hn;
                if (done) break;
            }
        } else {
            ++st.unbracketed;
            h = h_guess;
            for (int it = 0; it < 30; ++it) {
                const double dh = df(h);
                if (dh == 0) break;
                const double step = f(h) / dh;
                h -= step;
                if (!(std::fabs(step) > tol)) break;
            }
        }
        return coord(t, h);
    }

    // Barycentrics of o + t d on the flat triangle at height h: x - q0 = b e1 + c e2.
    ShellCoord coord(double t, double h) const {
        const V3 e1 = E1 + h * D1, e2 = E2 + h * D2;
        const V3 w = (o - p0) + t * d - h * n0;
        const V3 nrm = C0 + h * (C1 + h * C2);
        const double inv = 1.0 / dot(nrm, nrm);
        ShellCoord c;
        c.h = h;
        c.bary[1] = dot(cross(w, e2), nrm) * inv;
        c.bary[2] = dot(cross(e1, w), nrm) * inv;
        c.bary[0] = 1 - c.bary[1] - c.bary[2];
        return c;
    }
};

struct Sample {
    double t, g;
    ShellCoord x;
};

struct Marcher {
    const ShellScene& sc;
    const Ray& r;
    const MarchParams& mp;
    int64_t f;
    TriCtx tri;
    ShellTri s;
    ShellMap map;
    double dt;  // step in t
    double u;   // first-step fraction in (0, 1]
    double g_tol;  // |g| below which a sample counts as on the surface (rounding level)
    MarchHit& hit;
    MarchStats& st;

    // g = h_x - h(a, b, c): > 0 above the limit surface, < 0 below.
    Sample sample(double t, double h_guess) const {
        Sample q;
        q.t = t;
        q.x = map.at(t, h_guess, st);
        const EvalPoint e = make_point(tri, q.x.bary[0], q.x.bary[1], q.x.bary[2]);
        q.g = q.x.h - eval_height(sc.prog, e);
        ++hit.evals;
        return q;
    }

    V3 surface(double b, double c) const {
        const EvalPoint e = make_point(tri, 1 - b - c, b, c);
        ++hit.evals;
        return e.P + eval_height(sc.prog, e) * e.n;
    }

    // Unit normal of the limit surface at (b, c): central differences of S in barycentric
    // space (eps 1e-6 of the face: truncation ~1e-12, rounding ~1e-10 relative), oriented
    // like the face, as direct's micro-triangle normals. The evaluators extend smoothly past
    // the face's edges, so the stencil may stick out by eps.
    V3 normal(double b, double c) const {
        const double eps = 1e-6;
        const V3 Sb = surface(b + eps, c) - surface(b - eps, c);
        const V3 Sc = surface(b, c + eps) - surface(b, c - eps);
        return normalize(cross(Sb, Sc));
    }

    // A sign change of g in (A.t, B.t]: Illinois false position, at most `refine` iterations
    // (fewer once g at the estimate is zero to rounding). Returns the root estimate (linear
    // interpolation of the final bracket) and its coordinates.
    Sample refine(Sample A, Sample B) const {
        int side = 0;
        for (int it = 0; it < mp.refine; ++it) {
            if (std::fabs(A.g) <= g_tol) return A;
            if (std::fabs(B.g) <= g_tol) return B;
            double tm = B.t - B.g * (B.t - A.t) / (B.g - A.g);
            if (!(tm > std::min(A.t, B.t) && tm < std::max(A.t, B.t))) tm = 0.5 * (A.t + B.t);
            const Sample M = sample(tm, 0.5 * (A.x.h + B.x.h));
            if ((M.g > 0) == (B.g > 0)) {
                B = M;
                if (side == -1) A.g *= 0.5;  // Illinois: halve the stale end's weight
                side = -1;
            } else {
                A = M;
                if (side == +1) B.g *= 0.5;
                side = +1;
            }
        }
        if (A.g == 0) return A;
        if (B.g == 0) return B;
        Sample R;
        R.t = B.t - B.g * (B.t - A.t) / (B.g - A.g);
        if (!(R.t >= std::min(A.t, B.t) && R.t <= std::max(A.t, B.t))) R.t = 0.5 * (A.t + B.t);
        R.x = map.at(R.t, 0.5 * (A.x.h + B.x.h), st);
        R.g = 0;
        return R;
    }

    // Accept a root only inside this face's domain (a neighbour owns the rest).
    bool in_domain(const ShellCoord& x) const {
        const double tol = 1e-9;
        return x.bary[0] >= -tol && x.bary[1] >= -tol && x.bary[2] >= -tol && x.h >= map.lo &&
               x.h <= map.hi;
    }

    // One inside interval: samples at the entry, entry + (u + k) dt, and the exit; at most
    // kMaxSteps + 2 of them, and every sample strictly after the previous one.
    void march(double t_in, double t_out, double& tbest) const {
        const double ta = std::max(t_in, r.tmin);
        if (!(ta <= std::min(t_out, tbest))) return;
        double step = dt;
        const double span = std::min(t_out, tbest) - ta;
        if (span > step * double(kMaxSteps)) {
            step = span / double(kMaxSteps);
            ++st.capped;
        }
        Sample A = sample(ta, 0.5 * (s.h_lo + s.h_hi));
        ++hit.steps;
        double slope = 0;  // dh_x/dt from the last two samples: the next Newton start
        for (int64_t k = 0;; ++k) {
            // Sample one step past t_best: the crossing's bracket is then the same whatever
            // t_max is, so t_max = t* returns the hit t* bitwise (the interval is closed).
            const double tend = std::min(t_out, tbest + step);
            double tb = ta + (u + double(k)) * step;
            if (tb > tend || k >= kMaxSteps) tb = tend;
            if (!(tb > A.t)) {
                if (A.t >= tend) return;
                // The step rounds to nothing at this t (|t| >> step, e.g. an origin at 1e30):
                // advance by one ulp instead of looping until k * step becomes visible.
                tb = std::min(tend, std::nextafter(A.t, INFINITY));
            }
            const Sample B = sample(tb, A.x.h + slope * (tb - A.t));
            ++hit.steps;
            if ((B.g > 0) != (A.g > 0)) {
                const Sample R = refine(A, B);
                if (!(R.t < tbest)) return;  // on the sample clipped at t_best: not nearer
                if (in_domain(R.x)) {
                    tbest = R.t;
                    set_hit(hit, R.t, int32_t(f), R.x.bary[1], R.x.bary[2],
                            normal(R.x.bary[1], R.x.bary[2]));
                    return;
                }
                ++st.rejected;
            }
            if (tb >= tend) return;
            slope = (B.x.h - A.x.h) / (B.t - A.t);
            A = B;
        }
    }
};

inline double mean_edge(const ShellTri& s) {
    return (length(s.p[1] - s.p[0]) + length(s.p[2] - s.p[1]) + length(s.p[0] - s.p[2])) / 3;
}

}  // namespace detail

// First hit of one ray (index `ray`, for the jitter hash) over all base triangles.
inline void trace_march_ray(const ShellScene& sc, const MarchParams& mp, const Ray& r,
                            uint64_t ray, MarchHit& hit, MarchStats& st) {
    double tbest = start_hit(hit, r);
    const double inv_len = 1.0 / length(r.d);
    const double u = mp.jitter ? march_jitter(mp.seed, ray) : 1.0;
    sc.bvh.traverse(r, tbest, [&](int32_t f, double& tb) {
        const ShellTri s = shell_tri(sc.mesh, f);
        const double edge = detail::mean_edge(s);
        // Far from the face (|o - centroid| > 1e3 edges), march a copy of the ray whose origin
        // is moved to the point nearest the centroid, t measured from there (tc): the shell
        // intervals and the cubic's coefficients then carry no cancellation of |o| (an origin
        // at 1e10 against a unit scene left every sample unbracketed, and the ray missed).
        const V3 oc = r.o - (1.0 / 3) * (s.p[0] + s.p[1] + s.p[2]);
        const double tc = dot(oc, oc) > 1e6 * edge * edge ? -dot(oc, r.d) / dot(r.d, r.d) : 0.0;
        const Ray rl = tc == 0 ? r : make_ray(r.o + tc * r.d, r.d, r.tmin - tc, r.tmax - tc);
        detail::Marcher m{sc, rl, mp, f, {}, s, {}, 0, u, 0, hit, st};
        const ShellIntervals iv = line_shell(rl, m.s);
        if (iv.count == 0) return;
        m.tri = tri_ctx(sc.mesh, f);
        m.map.init(rl, m.s);
        // A user's step is a world length: into the tracer's frame (frame.hpp).
        const double step = mp.step > 0 ? mp.step * sc.prog.frame_scale : edge / sc.mesh.N[f];
        m.dt = step * inv_len;
        if (!(m.dt > 0)) return;  // a face with no extent (zero edges) has nothing to hit
        m.map.widen(1e-9 * edge);
        m.g_tol = 1e-15 * (m.s.h_hi - m.s.h_lo + std::fabs(m.s.h_lo) + std::fabs(m.s.h_hi));
        double tbl = tb - tc;
        const double tbl0 = tbl;
        for (int q = 0; q < iv.count; ++q) {
            // Neighbouring faces compute their shared side patch's crossing independently, so
            // their intervals can leave a gap of a few ulps, and a surface crossing exactly on
            // the seam would fall into it (measured: 20% of rays aimed at base edges missed
            // their hit). Widen every interval so that neighbours overlap instead: 1e-10 of the
            // face's edge plus 1e-13 of t, in bary far inside in_domain's 1e-9 tolerance.
            const double pad = 1e-10 * edge * inv_len + 1e-13 * std::fabs(iv.in[q].t);
            const double t_in = iv.in[q].t - pad, t_out = iv.out[q].t + pad;
            if (t_out < rl.tmin || t_in > tbl) continue;
            ++hit.shells;
            m.march(t_in, t_out, tbl);
        }
        if (tbl < tbl0) {  // a hit on this face, in rl's t
            tb = tc + tbl;
            hit.t = tb;
        }
    });
}

}  // namespace dispbench
