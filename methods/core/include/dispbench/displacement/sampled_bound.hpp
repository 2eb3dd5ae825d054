// Bound of a smooth displacement over one triangle by dense sampling plus a Lipschitz margin:
// the largest change between neighbouring samples, applied once more beyond the extremes.
// For types without an analytic bound; the bound tests check it against far denser sampling.
#pragma once
#include <algorithm>
#include <cmath>

#include "program.hpp"

namespace dispbench::disp {

template <class F>
Interval sampled_bound(const TriCtx& tri, F&& h, int M = 24) {
    double lo = INFINITY, hi = -INFINITY, step = 0.0;
    // Row-by-row over the level-M grid; compare each sample with its left and lower neighbour.
    double prev_row[64 + 1];
    for (int i = 0; i <= M; ++i) {
        double left = NAN;
        for (int j = 0; j + i <= M; ++j) {
            int k = M - i - j;
            double v = h(make_point(tri, double(i) / M, double(j) / M, double(k) / M));
            lo = std::min(lo, v);
            hi = std::max(hi, v);
            if (j > 0) step = std::max(step, std::fabs(v - left));
            if (i > 0) step = std::max(step, std::fabs(v - prev_row[j]));
            left = v;
            prev_row[j] = v;
        }
    }
    return {lo - step, hi + step};
}

}  // namespace dispbench::disp
