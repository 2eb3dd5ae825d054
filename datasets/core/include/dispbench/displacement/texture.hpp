// {"type": "texture", "image": (H, W), "amplitude", "offset", "scale": [su, sv], "wrap"}:
// h = offset + amplitude * bilinear(image, su * u, sv * v), over the per-vertex uv.
// Texel (r, c) has its centre at ((c + 0.5) / W, (r + 0.5) / H) in uv; "repeat" wraps the
// indices, "clamp" clamps them to the border.
//
// Parameters: H, W, wrap (1 repeat, 0 clamp), su, sv, amplitude, offset, then H*W texels, row
// by row.
// Bounds (texture_box, over a sub-triangle tau of the face; uv and so the continuous texel
// coordinates are affine on tau). Where tau's footprint covers several texel cells: a
// bilinear sample is a convex combination of the 4 texels around it, so the min/max over
// the texels its points use bounds h, met with a Lipschitz box around the centroid (the
// bilinear's slopes are bounded by the largest texel steps).
// Where it lies in one cell, the range is exact: f = a + b x + c y + d x y has no interior
// extremum (its Hessian is indefinite or 0), so the extremes over the triangle lie on its
// edges, along which f is quadratic: the corners and each edge's critical point. The face's
// branch and bound (interval.hpp) splits tau until its pieces are single cells or harmless.
#pragma once
#include <algorithm>
#include <cmath>

#include "interval.hpp"
#include "program.hpp"

namespace dispbench::disp {

inline constexpr int kTexturePixelOffset = 7;

struct TextureParams {
    int H, W;
    bool wrap;
    double su, sv, amplitude, offset;
    const double* texels;

    int col(int64_t c) const { return wrap ? int(((c % W) + W) % W) : int(std::clamp<int64_t>(c, 0, W - 1)); }
    int row(int64_t r) const { return wrap ? int(((r % H) + H) % H) : int(std::clamp<int64_t>(r, 0, H - 1)); }
    double at(int64_t r, int64_t c) const { return texels[int64_t(row(r)) * W + col(c)]; }
};

inline TextureParams texture_params(const DispProgram& prog, int node) {
    const double* q = prog.par(node);
    return {int(q[0]), int(q[1]), q[2] != 0.0, q[3], q[4], q[5], q[6], q + kTexturePixelOffset};
}

inline double texture_eval(const DispProgram& prog, int node, const EvalPoint& e) {
    TextureParams tp = texture_params(prog, node);
    // Continuous texel coordinates: texel centres at integers.
    double x = tp.su * e.uv[0] * tp.W - 0.5, y = tp.sv * e.uv[1] * tp.H - 0.5;
    double fx = std::floor(x), fy = std::floor(y);
    double tx = x - fx, ty = y - fy;
    int64_t c = int64_t(fx), r = int64_t(fy);
    double top = (1.0 - tx) * tp.at(r, c) + tx * tp.at(r, c + 1);
    double bot = (1.0 - tx) * tp.at(r + 1, c) + tx * tp.at(r + 1, c + 1);
    return tp.offset + tp.amplitude * ((1.0 - ty) * top + ty * bot);
}

inline Iv texture_box(const DispProgram& prog, int node, const TriCtx& tri, const SubTri& st) {
    TextureParams tp = texture_params(prog, node);
    double x[3], y[3];
    for (int k = 0; k < 3; ++k) {
        double u = st.b[k][0] * tri.uv[0][0] + st.b[k][1] * tri.uv[1][0] + st.b[k][2] * tri.uv[2][0];
        double v = st.b[k][0] * tri.uv[0][1] + st.b[k][1] * tri.uv[1][1] + st.b[k][2] * tri.uv[2][1];
        x[k] = tp.su * u * tp.W - 0.5;
        y[k] = tp.sv * v * tp.H - 0.5;
    }
    const double x0 = std::min({x[0], x[1], x[2]}), x1 = std::max({x[0], x[1], x[2]});
    const double y0 = std::min({y[0], y[1], y[2]}), y1 = std::max({y[0], y[1], y[2]});
    const double fx0 = std::floor(x0), fy0 = std::floor(y0);
    double lo = INFINITY, hi = -INFINITY;
    // One cell, with a margin of 1e-9 texel inside its borders for the rounding of uv.
    const double eps = 1e-9;
    if (std::floor(x1) == fx0 && std::floor(y1) == fy0 && x0 - fx0 > eps && y0 - fy0 > eps &&
        fx0 + 1 - x1 > eps && fy0 + 1 - y1 > eps) {
        const int64_t c = int64_t(fx0), r = int64_t(fy0);
        const double t00 = tp.at(r, c), t01 = tp.at(r, c + 1), t10 = tp.at(r + 1, c),
                     t11 = tp.at(r + 1, c + 1);
        // f = a + b X + C Y + d X Y in cell coordinates X = x - c, Y = y - r.
        const double a = t00, b = t01 - t00, C = t10 - t00, d = t11 - t10 - t01 + t00;
        auto f = [&](double X, double Y) { return a + b * X + C * Y + d * X * Y; };
        for (int k = 0; k < 3; ++k) {
            double X = x[k] - fx0, Y = y[k] - fy0;
            double v = f(X, Y);
            lo = std::min(lo, v), hi = std::max(hi, v);
            // Edge k -> k+1: f(t) quadratic, critical point where its derivative vanishes.
            double dX = x[(k + 1) % 3] - x[k], dY = y[(k + 1) % 3] - y[k];
            double q2 = d * dX * dY, q1 = b * dX + C * dY + d * (X * dY + Y * dX);
            if (q2 != 0.0) {
                double t = -q1 / (2.0 * q2);
                if (t > 0.0 && t < 1.0) {
                    double w = f(X + t * dX, Y + t * dY);
                    lo = std::min(lo, w), hi = std::max(hi, w);
                }
            }
        }
        // Rounding of the evaluator's and these sums: a few ulps of the texel magnitudes.
        double e = 1e-14 * (std::fabs(t00) + std::fabs(t01) + std::fabs(t10) + std::fabs(t11));
        lo -= e, hi += e;
    } else {
        // The texels that points of the footprint use (columns floor(x) and floor(x) + 1),
        // with 1e-9 texel of slack for the rounding of uv; at most the whole image per axis.
        int64_t c0 = int64_t(std::floor(x0 - eps)), c1 = int64_t(std::floor(x1 + eps)) + 1;
        int64_t r0 = int64_t(std::floor(y0 - eps)), r1 = int64_t(std::floor(y1 + eps)) + 1;
        if (c1 - c0 + 1 > tp.W) c0 = 0, c1 = tp.W - 1;
        if (r1 - r0 + 1 > tp.H) r0 = 0, r1 = tp.H - 1;
        // Their range, and the largest texel steps along x and y: on a cell the bilinear's
        // x-slope lies between its two rows' steps, so these bound |df/dx| and |df/dy|.
        double gx = 0.0, gy = 0.0;
        for (int64_t r = r0; r <= r1; ++r)
            for (int64_t c = c0; c <= c1; ++c) {
                double t = tp.at(r, c);
                lo = std::min(lo, t);
                hi = std::max(hi, t);
                if (c < c1) gx = std::max(gx, std::fabs(tp.at(r, c + 1) - t));
                if (r < r1) gy = std::max(gy, std::fabs(tp.at(r + 1, c) - t));
            }
        // Lipschitz box around the centroid (first order: converges as tau shrinks, where the
        // texel range does not).
        double xc = (x[0] + x[1] + x[2]) / 3.0, yc = (y[0] + y[1] + y[2]) / 3.0;
        double rx = std::max(xc - x0, x1 - xc) + eps, ry = std::max(yc - y0, y1 - yc) + eps;
        double fxc = std::floor(xc), fyc = std::floor(yc);
        double tx = xc - fxc, ty = yc - fyc;
        int64_t cc = int64_t(fxc), rc = int64_t(fyc);
        double top = (1.0 - tx) * tp.at(rc, cc) + tx * tp.at(rc, cc + 1);
        double bot = (1.0 - tx) * tp.at(rc + 1, cc) + tx * tp.at(rc + 1, cc + 1);
        double fc = (1.0 - ty) * top + ty * bot;
        double rad = gx * rx + gy * ry;
        double e = 1e-14 * std::max(std::fabs(lo), std::fabs(hi));
        lo = std::max(lo, fc - rad - e);
        hi = std::min(hi, fc + rad + e);
    }
    Iv img{lo, hi};
    return widen1(iv(tp.offset) + iv(tp.amplitude) * img);
}

}  // namespace dispbench::disp
