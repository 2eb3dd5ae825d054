// hier's node codec: node boxes as 8-bit codes inside their parent's decoded box and leaf
// height ranges as 16-bit codes inside the face's range (HierAxis: one arithmetic for
// encoding and decoding), and the slab tests of decoded boxes, four siblings at once.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "dispbench/bvh.hpp"
#include "dispbench/ray.hpp"
#include "dispbench/simd.hpp"
#include "hier_layout.hpp"

namespace dispbench {

// An interval [lo, hi] cut in n steps (255 for 8-bit codes): value(q) = min(lo + q step, hi),
// with step rounded up until value(n) is hi, so value(0) = lo and value(n) = hi exactly and
// value is monotone. Build and traversal use this one struct (no contraction,
// -ffp-contract=off), so they get the same doubles; it has no branch on the code.
struct HierAxis {
    double lo, hi, step;
    int n;
    HierAxis(double l, double h, int steps = 255)
        : lo(l), hi(h), step((h - l) * (1.0 / steps)), n(steps) {
        while (lo + double(n) * step < hi) step = next_up(step);
    }
    // std::nextafter(x, INFINITY) without the library call for x > 0 finite (step is): the
    // next double up is the next bit pattern.
    static double next_up(double x) {
        if (!(x > 0) || !std::isfinite(x)) return std::nextafter(x, INFINITY);
        uint64_t b;
        std::memcpy(&b, &x, 8);
        ++b;
        std::memcpy(&x, &b, 8);
        return x;
    }
    double at(int q) const { return std::min(lo + double(q) * step, hi); }
    // The largest code whose value is <= x (x in [lo, hi]).
    int down(double x) const {
        int q = step > 0 ? int(std::min(double(n), std::floor((x - lo) / step))) : 0;
        q = std::min(n, std::max(0, q));
        while (q > 0 && at(q) > x) --q;
        while (q < n && at(q + 1) <= x) ++q;
        return q;
    }
    // The smallest code whose value is >= x (x in [lo, hi]).
    int up(double x) const {
        int q = step > 0 ? int(std::min(double(n), std::ceil((x - lo) / step))) : n;
        q = std::min(n, std::max(0, q));
        while (q < n && at(q) < x) ++q;
        while (q > 0 && at(q - 1) >= x) --q;
        return q;
    }
};

namespace detail {

// A decoded box in double.
struct DBox {
    double lo[3], hi[3];
};

// A parent's decoded box as three axes, for decoding (and encoding) its four children.
struct DFrame {
    HierAxis ax[3];
    explicit DFrame(const DBox& p)
        : ax{{p.lo[0], p.hi[0]}, {p.lo[1], p.hi[1]}, {p.lo[2], p.hi[2]}} {}
    // Child c's decoded box; false for a virtual node.
    bool child(const HierQuad& qd, int c, DBox& b) const {
        if (qd.lo[0][c] > qd.hi[0][c]) return false;
        for (int a = 0; a < 3; ++a) b.lo[a] = ax[a].at(qd.lo[a][c]), b.hi[a] = ax[a].at(qd.hi[a][c]);
        return true;
    }
};

// Codes of the exact box b inside the parent's frame (b within it), rounded outward in
// HierAxis's arithmetic; an empty b (a virtual node) gets the marker.
inline void set_node_box(HierQuad& qd, int c, const DFrame& p, const Box& b) {
    if (!(b.lo.x <= b.hi.x)) {
        for (int a = 0; a < 3; ++a) qd.lo[a][c] = 255, qd.hi[a][c] = 0;
        return;
    }
    for (int a = 0; a < 3; ++a) {
        uint8_t& lo = qd.lo[a][c];
        uint8_t& hi = qd.hi[a][c];
        lo = uint8_t(p.ax[a].down(b.lo[a]));
        hi = uint8_t(p.ax[a].up(b.hi[a]));
        // Only a degenerate parent could invert them; then the whole parent range.
        if (lo > hi) lo = 0, hi = 255;
    }
}

// The per-ray walk (trace_hier_ray) is compiled twice (target_clones, AVX2 and baseline
// x86-64) with everything it calls forced inline, so that the vector tests below run in
// AVX2 registers inside one clone without a call per node.
#define HIER_INLINE DISPBENCH_INLINE
#define HIER_LAMBDA_INLINE DISPBENCH_LAMBDA_INLINE
#define HIER_CLONES DISPBENCH_CLONES

// Four doubles, one per sibling: GCC/Clang vector extensions. children_slab is inlined into
// both clones of trace_hier_ray: for AVX2 (one ymm register; the loader picks it where the
// CPU has it) and for baseline x86-64 (two SSE2 registers). Both run the same IEEE operations
// as the scalar code (no FMA: AVX2 does not imply it, and -ffp-contract=off), so the same
// doubles come out on every machine.
typedef double HierV4 __attribute__((vector_size(32)));
typedef int64_t HierM4 __attribute__((vector_size(32)));
typedef int32_t HierI4 __attribute__((vector_size(16)));
// Two doubles (x and y of one point): one SSE2 register.
typedef double HierV2 __attribute__((vector_size(16)));
typedef int64_t HierM2 __attribute__((vector_size(16)));

// Four 8-bit codes as doubles (exact). GCC widens bytes one by one from a vector
// conversion; two SSE2 unpacks do it in two instructions.
inline HierV4 codes4(const uint8_t* p) {
#if defined(__SSE2__)
    int32_t w;
    std::memcpy(&w, p, 4);
    const __m128i z = _mm_setzero_si128();
    const __m128i x = _mm_unpacklo_epi16(_mm_unpacklo_epi8(_mm_cvtsi32_si128(w), z), z);
    return __builtin_convertvector(HierI4(x), HierV4);
#else
    return HierV4{double(p[0]), double(p[1]), double(p[2]), double(p[3])};
#endif
}

// The four children of a node at once: each decoded exactly as DFrame::child does
// (HierAxis::at: the same operations, so the same doubles) and slab-tested exactly as
// box_slab does (the same comparisons, NaN ignored alike; computing all three axes before the
// verdict changes nothing, since t0 only grows and t1 only shrinks). Returns the mask of
// children entered; their boxes and entry t in cb, t0.
HIER_INLINE int children_slab(const DFrame& fr, const HierQuad& qd, const Ray& r, double tbest,
                         DBox cb[4], double t0[4]) {
    HierV4 vt0 = {r.tmin, r.tmin, r.tmin, r.tmin}, vt1 = {tbest, tbest, tbest, tbest};
    HierV4 vlo[3], vhi[3];
    // The ray's fields by axis as arrays: V3::operator[] is a branch chain GCC does not fold
    // in this loop (3.5 % of hier's instructions went there).
    const double ro[3] = {r.o.x, r.o.y, r.o.z}, ri[3] = {r.inv_d.x, r.inv_d.y, r.inv_d.z};
    for (int a = 0; a < 3; ++a) {
        const HierAxis& ax = fr.ax[a];
        const HierV4 ql = codes4(qd.lo[a]), qh = codes4(qd.hi[a]);
        const HierV4 lo = ax.lo + ql * ax.step, hi = ax.lo + qh * ax.step;
        const HierV4 top = {ax.hi, ax.hi, ax.hi, ax.hi};
        // std::min(v, hi) is (hi < v) ? hi : v.
        vlo[a] = top < lo ? top : lo;
        vhi[a] = top < hi ? top : hi;
        const double inv = ri[a], o = ro[a];
        clip_slab_lanes<HierV4>((vlo[a] - o) * inv, (vhi[a] - o) * inv, vt0, vt1);
    }
    const HierM4 in = vt0 <= vt1;
    int mask = 0;
    for (int c = 0; c < 4; ++c) {
        if (!in[c] || qd.lo[0][c] > qd.hi[0][c]) continue;
        mask |= 1 << c;
        t0[c] = vt0[c];
        for (int a = 0; a < 3; ++a) cb[c].lo[a] = vlo[a][c], cb[c].hi[a] = vhi[a][c];
    }
    return mask;
}

HIER_INLINE bool box_slab(const DBox& bx, const Ray& r, double tbest, double& t0) {
    double t1;
    const double ro[3] = {r.o.x, r.o.y, r.o.z}, ri[3] = {r.inv_d.x, r.inv_d.y, r.inv_d.z};
    return slab_test(bx, ro, ri, r.tmin, tbest, t0, t1);
}

}  // namespace detail

}  // namespace dispbench
