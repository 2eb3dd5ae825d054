// {"type": "texture", "image": (H, W), "amplitude", "offset", "scale": [su, sv], "wrap"}:
// h = offset + amplitude * bilinear(image, su * u, sv * v), over the per-vertex uv.
// Texel (r, c) has its centre at ((c + 0.5) / W, (r + 0.5) / H) in uv; "repeat" wraps the
// indices, "clamp" clamps them to the border.
//
// Parameters: H, W, wrap (1 repeat, 0 clamp), su, sv, amplitude, offset, then H*W texels, row
// by row. The bound: the uv of a point of the triangle lies in the bounding box of its three
// corner uvs, and a bilinear sample is a convex combination of the 4 texels around it, so the
// min/max over the texels of the box's covering index range bounds h (one texel of slack on
// each side absorbs rounding in the interpolated uv).
#pragma once
#include <algorithm>
#include <cmath>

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

inline Interval texture_bound(const DispProgram& prog, int node, const TriCtx& tri) {
    TextureParams tp = texture_params(prog, node);
    double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
    for (int c = 0; c < 3; ++c) {
        double x = tp.su * tri.uv[c][0] * tp.W - 0.5, y = tp.sv * tri.uv[c][1] * tp.H - 0.5;
        x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
    }
    // Covering index range, one texel of slack each side; at most the whole image per axis.
    int64_t c0 = int64_t(std::floor(x0)) - 1, c1 = int64_t(std::floor(x1)) + 2;
    int64_t r0 = int64_t(std::floor(y0)) - 1, r1 = int64_t(std::floor(y1)) + 2;
    if (c1 - c0 + 1 > tp.W) c0 = 0, c1 = tp.W - 1;
    if (r1 - r0 + 1 > tp.H) r0 = 0, r1 = tp.H - 1;
    double lo = INFINITY, hi = -INFINITY;
    for (int64_t r = r0; r <= r1; ++r)
        for (int64_t c = c0; c <= c1; ++c) {
            double t = tp.at(r, c);
            lo = std::min(lo, t);
            hi = std::max(hi, t);
        }
    double a = tp.offset + tp.amplitude * lo, b = tp.offset + tp.amplitude * hi;
    return {std::min(a, b), std::max(a, b)};
}

}  // namespace dispbench::disp
