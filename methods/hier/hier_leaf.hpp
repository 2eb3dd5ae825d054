// hier's traversal inside a leaf: the ray's frame of a face, the 2D test of a
// sub-triangle's height segments, the leaf descended by halves or scanned cell by cell,
// and the cell test (direct's watertight test, in direct's corner order).
#pragma once
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <new>

#include "dispbench/grid.hpp"
#include "dispbench/ray.hpp"
#include "hier_build.hpp"
#include "hier_codec.hpp"
#include "hier_layout.hpp"

namespace dispbench {

namespace detail {

struct LeafPoint {
    V3 S;
    double b, c;
    double x0, x1, y0, y1;  // box of the projected height segment (ray's shear frame)
    int g[3];               // real grid coordinates
    bool real, snapped, have;
};

// The face's corners in the ray's shear frame (ray.hpp): x, y of P - o and of n. A grid point's
// P and n are affine in its barycentrics, so theirs follow by interpolation; the rounding of
// that against grid_point's own is covered by `pad`.
struct FaceProj {
    double px[3], py[3], nx[3], ny[3];
    double pz[3], nz[3];  // t along the ray of P and the rate of t per unit h
    double ax, ay;        // unit axis across the face's mean projected normal (or zero)
    double pad, tpad;
};

// A corner of a sub-triangle in the ray's frame: FaceProj's quantities interpolated.
struct CornerProj {
    double px, py, nx, ny, pz, nz;
};

inline CornerProj midpoint(const CornerProj& a, const CornerProj& b) {
    return {0.5 * (a.px + b.px), 0.5 * (a.py + b.py), 0.5 * (a.nx + b.nx),
            0.5 * (a.ny + b.ny), 0.5 * (a.pz + b.pz), 0.5 * (a.nz + b.nz)};
}

inline FaceProj face_proj(const MeshView& m, int64_t f, const Ray& r, double hmax) {
    FaceProj fp;
    double mag = 0;
    const double o1 = std::fabs(r.o.x) + std::fabs(r.o.y) + std::fabs(r.o.z);
    for (int q = 0; q < 3; ++q) {
        const V3 P = m.p(m.corner(f, q)), n = m.n(m.corner(f, q)), a = P - r.o;
        fp.px[q] = a[r.kx] - r.Sx * a[r.kz];
        fp.py[q] = a[r.ky] - r.Sy * a[r.kz];
        fp.nx[q] = n[r.kx] - r.Sx * n[r.kz];
        fp.ny[q] = n[r.ky] - r.Sy * n[r.kz];
        fp.pz[q] = r.Sz * a[r.kz];
        fp.nz[q] = r.Sz * n[r.kz];
        const double p1 = std::fabs(P.x) + std::fabs(P.y) + std::fabs(P.z);
        const double n1 = std::fabs(n.x) + std::fabs(n.y) + std::fabs(n.z);
        mag = std::max(mag, p1 + o1 + hmax * n1);
    }
    // |Sx|, |Sy| <= 1: every term of the shear frame is within 3 mag; 1e-9 of it is far above
    // the rounding of both computations.
    fp.pad = 3e-9 * mag;
    fp.tpad = fp.pad * std::fabs(r.Sz);
    // Along the normals' projection the height segments are long; across it they nearly
    // vanish, which makes this axis the sharp one of the 2D test.
    const double mx = fp.nx[0] + fp.nx[1] + fp.nx[2], my = fp.ny[0] + fp.ny[1] + fp.ny[2];
    const double ml = std::sqrt(mx * mx + my * my);
    fp.ax = ml > 0 ? -my / ml : 0.0;
    fp.ay = ml > 0 ? mx / ml : 0.0;
    return fp;
}

// A grid point's displaced position S and base barycentrics (b, c) from its real grid
// coordinates g. Stored heights give the same doubles as evaluation: an interior point's S is
// grid_point's own expression P + h n on the stored h (grid.hpp), and a boundary point (which
// may be snapped to a coarser edge) is stored whole.
template <class Pt>
inline void hier_eval_at(const LeafGrid& lg, const int g[3], Pt& p) {
    if (lg.h) {
        const FaceGrid& fg = lg.fg;
        const int i = g[0], j = g[1], k = g[2];
        p.b = j * fg.invN;
        p.c = k * fg.invN;
        if (i != 0 && j != 0 && k != 0) {
            EvalPoint e;
            fg.interior(i, j, k, e);
            p.S = e.P + lg.h[hier_point_index(fg.N, j, k)] * e.n;
        } else {
            p.S = lg.edge[hier_edge_index(fg.N, j, k)];
        }
        return;
    }
    const GridPoint gp = lg.fg.point(g[0], g[1], g[2]);
    p.S = gp.S;
    p.b = gp.bary[1];
    p.c = gp.bary[2];
}

// The point's displaced position, on first use.
inline void hier_eval(const LeafGrid& lg, LeafPoint& p) {
    if (p.have) return;
    hier_eval_at(lg, p.g, p);
    p.have = true;
}

// Displaced grid points of one leaf visit, direct-mapped by grid coordinates: the cells a ray
// reaches in a leaf share most of their corners.
struct PointCache {
    static constexpr int kSize = 32;
    int key[kSize][2];
    LeafPoint pt[kSize];
    PointCache() {
        for (auto& k : key) k[0] = -1;
    }
    const LeafPoint& get(const LeafGrid& lg, const int g[3]) {
        const int slot = (g[1] * 7 + g[2]) & (kSize - 1);
        LeafPoint& p = pt[slot];
        if (key[slot][0] != g[1] || key[slot][1] != g[2]) {
            key[slot][0] = g[1], key[slot][1] = g[2];
            for (int q = 0; q < 3; ++q) p.g[q] = g[q];
            p.have = false;
            hier_eval(lg, p);
        }
        return p;
    }
};

template <class Pt>
inline bool hier_hit_cell(int64_t f, const Pt& a, const Pt& b, const Pt& c, const Ray& r,
                          HierHit& hit, double& tbest) {
    TriHit th;
    if (!intersect_triangle(r, a.S, b.S, c.S, r.tmin, tbest, th)) return false;
    tbest = th.t;
    hit.t = th.t;
    hit.prim = int32_t(f);
    hit.b = th.u * a.b + th.v * b.b + th.w * c.b;
    hit.c = th.u * a.c + th.v * b.c + th.w * c.c;
    hit.normal = normalize(cross(b.S - a.S, c.S - a.S));
    return true;
}

inline bool hier_test_cell(const LeafGrid& lg, LeafPoint& a, LeafPoint& b, LeafPoint& c, const Ray& r,
                           HierHit& hit, double& tbest) {
    if (!(a.real && b.real && c.real)) return false;
    if (!(a.snapped || b.snapped || c.snapped)) {
        // The ray is the origin of the shear frame.
        if (std::min({a.x0, b.x0, c.x0}) > 0 || std::max({a.x1, b.x1, c.x1}) < 0 ||
            std::min({a.y0, b.y0, c.y0}) > 0 || std::max({a.y1, b.y1, c.y1}) < 0)
            return false;
    }
    detail::hier_eval(lg, a);
    detail::hier_eval(lg, b);
    detail::hier_eval(lg, c);
    ++hit.cells;
    return hier_hit_cell(lg.fg.f, a, b, c, r, hit, tbest);
}

// The one cell of a side-1 sub-triangle: corner q is v +- e_q, direct's corner order for
// a lower (upright) and an upper (inverted) cell alike.
inline bool hier_test_unit(const LeafGrid& lg, const HierTri& t, int M, PointCache& cache,
                           const Ray& r, HierHit& hit, double& tbest) {
    const int N = lg.fg.N;
    const detail::LeafPoint* p[3];
    for (int q = 0; q < 3; ++q) {
        int g[3] = {t.v[0], t.v[1], t.v[2]};
        g[q] += t.up ? 1 : -1;
        if (g[0] < M - N) return false;  // a virtual cell
        g[0] -= M - N;
        p[q] = &cache.get(lg, g);
    }
    ++hit.cells;
    return hier_hit_cell(lg.fg.f, *p[0], *p[1], *p[2], r, hit, tbest);
}

// Whether sub-triangle t holds a real point of an edge towards a coarser neighbour.
inline bool hier_touches_coarser_edge(const HierScene& sc, int64_t f, const HierTri& t) {
    if (!sc.mesh.edge_N) return false;
    const int N = sc.mesh.N[f], M = sc.faces[size_t(f)].M;
    for (int q = 0; q < 3; ++q) {
        if (sc.mesh.edge_N[3 * f + q] >= N) continue;
        const int lowest = t.up ? t.v[q] : t.v[q] - t.s, edge = q == 0 ? M - N : 0;
        if (lowest <= edge) return true;
    }
    return false;
}

// The 2D test of test_leaf: can the ray meet the hull of t's corner segments?
// Corner q of sub-triangle t in the ray's frame. Virtual corners (outside the face)
// extrapolate P and n: still affine.
inline CornerProj hier_corner_proj(const HierTri& t, int q, int N, int M, const FaceProj& fp) {
    int g[3] = {t.v[0], t.v[1], t.v[2]};
    g[q] += t.up ? t.s : -t.s;
    const double invN = 1.0 / N;
    const double w[3] = {(g[0] - (M - N)) * invN, g[1] * invN, g[2] * invN};
    auto mix = [&](const double* a) { return w[0] * a[0] + w[1] * a[1] + w[2] * a[2]; };
    return {mix(fp.px), mix(fp.py), mix(fp.nx), mix(fp.ny), mix(fp.pz), mix(fp.nz)};
}

// The 2D test of test_leaf on three corners; tlb: a lower bound of t over their hull (t
// is affine along the ray's axis kz).
inline bool hier_ray_in_segments(const CornerProj c[3], double lo, double hi, const FaceProj& fp,
                                 double& tlb) {
    double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
    double a0 = INFINITY, a1 = -INFINITY, z0 = INFINITY;
    for (int q = 0; q < 3; ++q) {
        const detail::CornerProj& k = c[q];
        x0 = std::min(x0, k.px + std::min(lo * k.nx, hi * k.nx));
        x1 = std::max(x1, k.px + std::max(lo * k.nx, hi * k.nx));
        y0 = std::min(y0, k.py + std::min(lo * k.ny, hi * k.ny));
        y1 = std::max(y1, k.py + std::max(lo * k.ny, hi * k.ny));
        const double ap = fp.ax * k.px + fp.ay * k.py, an = fp.ax * k.nx + fp.ay * k.ny;
        a0 = std::min(a0, ap + std::min(lo * an, hi * an));
        a1 = std::max(a1, ap + std::max(lo * an, hi * an));
        z0 = std::min(z0, k.pz + std::min(lo * k.nz, hi * k.nz));
    }
    // Extrapolated corners reach about twice the face's magnitude: four times the pad.
    const double pad = 4 * fp.pad;
    tlb = z0 - 4 * fp.tpad;
    return x0 - pad <= 0 && x1 + pad >= 0 && y0 - pad <= 0 && y1 + pad >= 0 &&
           a0 - 2 * pad <= 0 && a1 + 2 * pad >= 0;
}

template <int Cap>
bool hier_scan_cells_n(const HierScene& sc, int64_t f, const HierTri& t, double lo, double hi,
                       const FaceProj& fp, const Ray& r, HierHit& hit, double& tbest) {
    const HierFace& hf = sc.faces[size_t(f)];
    const int N = sc.mesh.N[f], M = hf.M;
    const double invN = 1.0 / N;
    const int32_t* eN = sc.mesh.edge_N ? sc.mesh.edge_N + 3 * f : nullptr;
    const detail::LeafGrid lg = sc.leaf_grid(f, N);  // the face's constants once per scan
    detail::LeafPoint rows[2][Cap + 1];
    const int sg = t.up ? 1 : -1;
    // Along a row (x2 fixed) a step in u moves x1 by sg and x0 by -sg, so the projected
    // P and n are affine in u: each row starts from the interpolation and steps by the
    // same increments (a few roundings of the face's magnitude, far below fp.pad).
    const detail::HierV2 dP = {sg * (fp.px[1] - fp.px[0]) * invN,
                               sg * (fp.py[1] - fp.py[0]) * invN};
    const detail::HierV2 dn = {sg * (fp.nx[1] - fp.nx[0]) * invN,
                               sg * (fp.ny[1] - fp.ny[0]) * invN};
    const detail::HierV2 vlo = {lo, lo}, vhi = {hi, hi}, vpad = {fp.pad, fp.pad};
    auto fill = [&](detail::LeafPoint* row, int v) {
        const int x2 = t.v[2] + sg * v;
        // The row's first point (u = 0), real or virtual (then extrapolated: still affine).
        const double w[3] = {(M - t.v[1] - x2 - (M - N)) * invN, t.v[1] * invN, x2 * invN};
        const detail::HierV2 P0 = {w[0] * fp.px[0] + w[1] * fp.px[1] + w[2] * fp.px[2],
                                   w[0] * fp.py[0] + w[1] * fp.py[1] + w[2] * fp.py[2]};
        const detail::HierV2 n0 = {w[0] * fp.nx[0] + w[1] * fp.nx[1] + w[2] * fp.nx[2],
                                   w[0] * fp.ny[0] + w[1] * fp.ny[1] + w[2] * fp.ny[2]};
        for (int u = 0; u + v <= t.s; ++u) {
            detail::LeafPoint& p = row[u];
            const int x1 = t.v[1] + sg * u, x0 = M - x1 - x2;
            p.real = x0 >= M - N;
            p.have = false;
            if (!p.real) continue;
            p.g[0] = x0 - (M - N), p.g[1] = x1, p.g[2] = x2;
            const int zeros = (p.g[0] == 0) + (p.g[1] == 0) + (p.g[2] == 0);
            p.snapped = false;
            if (zeros == 1 && eN) {
                const int e = p.g[0] == 0 ? 0 : (p.g[1] == 0 ? 1 : 2);
                p.snapped = eN[e] < N;
            }
            // (x, y) of P and n, and the box of P + [lo, hi] n, both axes at once.
            const double fu = double(u);
            const detail::HierV2 P = P0 + fu * dP, n = n0 + fu * dn;
            const detail::HierV2 a = vlo * n, b = vhi * n;
            const detail::HierV2 mn = b < a ? b : a, mx = a < b ? b : a;
            const detail::HierV2 bl = P + mn - vpad, bh = P + mx + vpad;
            p.x0 = bl[0], p.y0 = bl[1], p.x1 = bh[0], p.y1 = bh[1];
        }
    };
    bool better = false;
    fill(rows[0], 0);
    for (int v = 0; v < t.s; ++v) {
        detail::LeafPoint* p0 = rows[v & 1];
        detail::LeafPoint* p1 = rows[(v + 1) & 1];
        fill(p1, v + 1);
        for (int u = 0; u + v < t.s; ++u) {
            // Cell A: local (u, v), (u + 1, v), (u, v + 1); cell B: (u + 1, v),
            // (u + 1, v + 1), (u, v + 1). Upright, A is a lower cell of the face and B an
            // upper one; inverted, the other way round. This local order is direct's
            // corner order in all four cases.
            better |= hier_test_cell(lg, p0[u], p0[u + 1], p1[u], r, hit, tbest);
            if (u + v + 1 < t.s)
                better |= hier_test_cell(lg, p1[u + 1], p1[u], p0[u + 1], r, hit, tbest);
        }
    }
    return better;
}

// One point of a vector scan, evaluated on first use.
struct ScanPoint {
    V3 S;
    double b, c;
};

// A scan row's culling verdicts: four planes of 16 bits (x0 > 0, x1 < 0, y0 > 0, y1 < 0),
// point u's verdict at bit u of its plane. Rows hold at most nine points, so a shift by one
// point never carries a verdict into another plane's used bits.
inline uint64_t planes_any(uint64_t m) { return (m | (m >> 16) | (m >> 32) | (m >> 48)) & 0xffff; }
// Sign bits of two lanes' masks (lane 0 at bit 0).
inline uint64_t lane_bits(HierM2 m) {
#if defined(__SSE2__)
    return uint64_t(_mm_movemask_pd(__m128d(m)));
#else
    return uint64_t(m[0] & 1) | uint64_t(m[1] & 2);
#endif
}

// hier_scan_cells_n for a sub-triangle of side s <= 8 (rows of at most nine points), the
// whole leaf culled with bit masks before any cell is touched. Per row, two points at a time
// (HierV2 lanes along u), the same doubles as hier_scan_cells_n's fill: the row's first point
// by interpolation, then P0 + u dP and n0 + u dn, the box of P + [lo, hi] n padded by fp.pad,
// each an IEEE operation of the scalar code on the same operands (no FMA), so every x0, x1,
// y0, y1 is bitwise the scalar code's. A point's four verdicts (x0 > 0, x1 < 0, y0 > 0,
// y1 < 0: the ray is the frame's origin) are bits of the row's four planes (one movemask per
// plane and pair of points); a cell is rejected when one verdict holds at all three of its
// corners, which is the scalar test min(x0) > 0 || max(x1) < 0 || ... (for numbers; a NaN
// verdict is false, so such a cell is kept: never fewer candidates), so a row's cells are
// culled by three ANDs of row masks. Real (non-virtual) corners and snapped ones are bit
// masks too. The candidates are then tested in the scalar code's order (rows v, then u,
// cell A before cell B), with the same lazy evaluation and watertight test: the hits and
// every counter are the scalar code's (tests/cpp/test_core.cpp compares the two).
inline bool hier_scan_cells_vec(const HierScene& sc, int64_t f, const HierTri& t, double lo,
                                     double hi, const FaceProj& fp, const Ray& r, HierHit& hit,
                                     double& tbest) {
    constexpr int kRows = 9;
    const HierFace& hf = sc.faces[size_t(f)];
    const int N = sc.mesh.N[f], M = hf.M, s = t.s;
    const double invN = 1.0 / N;
    const int32_t* eN = sc.mesh.edge_N ? sc.mesh.edge_N + 3 * f : nullptr;
    const bool coarse = eN && (eN[0] < N || eN[1] < N || eN[2] < N);
    const int sg = t.up ? 1 : -1;
    const double dPx = sg * (fp.px[1] - fp.px[0]) * invN, dPy = sg * (fp.py[1] - fp.py[0]) * invN;
    const double dnx = sg * (fp.nx[1] - fp.nx[0]) * invN, dny = sg * (fp.ny[1] - fp.ny[0]) * invN;
    const HierV2 fu0 = {0, 1};
    uint64_t cull[kRows];
    uint32_t real[kRows], snap[kRows];
    for (int v = 0; v <= s; ++v) {
        const int x2 = t.v[2] + sg * v;
        const double w[3] = {(M - t.v[1] - x2 - (M - N)) * invN, t.v[1] * invN, x2 * invN};
        const double P0x = w[0] * fp.px[0] + w[1] * fp.px[1] + w[2] * fp.px[2];
        const double P0y = w[0] * fp.py[0] + w[1] * fp.py[1] + w[2] * fp.py[2];
        const double n0x = w[0] * fp.nx[0] + w[1] * fp.nx[1] + w[2] * fp.nx[2];
        const double n0y = w[0] * fp.ny[0] + w[1] * fp.ny[1] + w[2] * fp.ny[2];
        const int len = s - v + 1;
        uint64_t cm = 0;
        for (int u = 0; u < len; u += 2) {
            const HierV2 fu = fu0 + double(u);
            const HierV2 Px = P0x + fu * dPx, Py = P0y + fu * dPy;
            const HierV2 nx = n0x + fu * dnx, ny = n0y + fu * dny;
            const HierV2 ax = lo * nx, bx = hi * nx, ay = lo * ny, by = hi * ny;
            const HierV2 mnx = bx < ax ? bx : ax, mxx = ax < bx ? bx : ax;
            const HierV2 mny = by < ay ? by : ay, mxy = ay < by ? by : ay;
            const HierV2 x0 = Px + mnx - fp.pad, x1 = Px + mxx + fp.pad;
            const HierV2 y0 = Py + mny - fp.pad, y1 = Py + mxy + fp.pad;
            cm |= (lane_bits(x0 > 0) | (lane_bits(x1 < 0) << 16) | (lane_bits(y0 > 0) << 32) |
                   (lane_bits(y1 < 0) << 48))
                  << u;
        }
        cull[v] = cm;
        // Point u is real iff its first coordinate g0 = g0(0) - sg u is >= 0.
        const int g00 = N - t.v[1] - x2;
        const uint32_t row = (uint32_t(1) << len) - 1;
        if (sg > 0)
            real[v] = g00 < 0 ? 0 : row & ((uint32_t(2) << std::min(g00, 15)) - 1);
        else
            real[v] = -g00 >= len ? 0 : row & ~((uint32_t(1) << std::max(0, -g00)) - 1);
        snap[v] = 0;
        if (coarse) {
            for (int u = 0; u < len; ++u) {
                const int g[3] = {g00 - sg * u, t.v[1] + sg * u, x2};
                if (g[0] < 0) continue;
                const int zeros = (g[0] == 0) + (g[1] == 0) + (g[2] == 0);
                if (zeros != 1) continue;
                const int e = g[0] == 0 ? 0 : (g[1] == 0 ? 1 : 2);
                if (eN[e] < N) snap[v] |= uint32_t(1) << u;
            }
        }
    }
    // The face's constants and the points, on the first candidate only.
    alignas(LeafGrid) unsigned char lg_mem[sizeof(LeafGrid)];
    const LeafGrid* lg = nullptr;
    // Raw storage: a point is constructed when first evaluated (V3 zero-fills itself).
    alignas(ScanPoint) unsigned char pts_mem[kRows][kRows][sizeof(ScanPoint)];
    uint32_t have[kRows] = {};
    auto point = [&](int v, int u) HIER_LAMBDA_INLINE -> const ScanPoint& {
        ScanPoint& p = *reinterpret_cast<ScanPoint*>(pts_mem[v][u]);
        if (!((have[v] >> u) & 1)) {
            have[v] |= uint32_t(1) << u;
            new (&p) ScanPoint;
            if (!lg) lg = new (lg_mem) LeafGrid(sc.leaf_grid(f, N));
            const int x2 = t.v[2] + sg * v, x1 = t.v[1] + sg * u;
            const int g[3] = {N - x1 - x2, x1, x2};
            hier_eval_at(*lg, g, p);
        }
        return p;
    };
    bool better = false;
    for (int v = 0; v < s; ++v) {
        // Cell A(u): points (u, v), (u + 1, v), (u, v + 1); cell B(u): (u + 1, v + 1),
        // (u, v + 1), (u + 1, v): hier_scan_cells_n's cells and corner order.
        const uint64_t c0 = cull[v], c1 = cull[v + 1];
        const uint64_t both = (c0 >> 1) & c1;
        const uint32_t rejA = uint32_t(planes_any(both & c0)), rejB = uint32_t(planes_any(both & (c1 >> 1)));
        const uint32_t r2 = (real[v] >> 1) & real[v + 1];
        const uint32_t realA = r2 & real[v], realB = r2 & (real[v + 1] >> 1);
        const uint32_t s2 = (snap[v] >> 1) | snap[v + 1];
        const uint32_t snapA = s2 | snap[v], snapB = s2 | (snap[v + 1] >> 1);
        const uint32_t candA = realA & (snapA | ~rejA) & ((uint32_t(1) << (s - v)) - 1);
        const uint32_t candB = realB & (snapB | ~rejB) & ((uint32_t(1) << (s - v - 1)) - 1);
        for (uint32_t m = candA | candB; m; m &= m - 1) {
            const int u = __builtin_ctz(m);
            if ((candA >> u) & 1) {
                const ScanPoint &a = point(v, u), &b = point(v, u + 1), &c = point(v + 1, u);
                ++hit.cells;
                better |= hier_hit_cell(f, a, b, c, r, hit, tbest);
            }
            if ((candB >> u) & 1) {
                const ScanPoint &a = point(v + 1, u + 1), &b = point(v + 1, u), &c = point(v, u + 1);
                ++hit.cells;
                better |= hier_hit_cell(f, a, b, c, r, hit, tbest);
            }
        }
    }
    return better;
}

// Every cell of sub-triangle t, each culled by its own corners' projected segments.
inline bool hier_scan_cells(const HierScene& sc, int64_t f, const HierTri& t, double lo, double hi,
                            const FaceProj& fp, const Ray& r, HierHit& hit, double& tbest) {
    // Sides up to 8 (the common case) in vector passes; wider ones point by point.
    return t.s <= 8 ? hier_scan_cells_vec(sc, f, t, lo, hi, fp, r, hit, tbest)
                    : hier_scan_cells_n<kHierMaxLeaf>(sc, f, t, lo, hi, fp, r, hit, tbest);
}

// Tests the real micro-triangles of leaf `leaf` (sub-triangle t) of face f that the ray can
// hit; true if one gave a nearer hit. With the leaf's heights in [lo, hi], every displaced
// point of a sub-triangle lies in the hull of its three corners' segments P + [lo, hi] n
// (P and n are affine in the barycentrics), so a sub-triangle whose six segment ends,
// projected along the ray, leave the ray outside their box holds no hit. The leaf is
// descended by halves on the fly with that test (nothing stored, no height evaluated), and
// only the cells reached are evaluated and intersected. A point snapped to a coarser
// neighbour's edge is not on its segment: a leaf touching such an edge is scanned cell by
// cell instead, with those cells always tested.
inline bool hier_test_leaf(const HierScene& sc, int64_t f, const HierTri& t, int64_t leaf,
                           const FaceProj& fp, const Ray& r, HierHit& hit, double& tbest) {
    const HierFace& hf = sc.faces[size_t(f)];
    const int N = sc.mesh.N[f], M = hf.M;
    double lo = hf.hlo, hi = hf.hhi;
    if (hf.K > 0) {
        const HierRange rg = sc.ranges[size_t(hf.rfirst + leaf)];
        const HierAxis hax(hf.hlo, hf.hhi, kHierRangeSteps);
        lo = hax.at(rg.lo);
        hi = hax.at(rg.hi);
    }
    ++hit.leaves;
    if (hier_touches_coarser_edge(sc, f, t)) return hier_scan_cells(sc, f, t, lo, hi, fp, r, hit, tbest);
    struct Sub {
        detail::HierTri t;
        detail::CornerProj c[3];
        double tlb;  // lower bound of t over the sub-triangle's hull
    };
    Sub stack[3 * 8 + 4];
    int sp = 0;
    Sub& root = stack[sp++];
    root.t = t;
    for (int q = 0; q < 3; ++q) root.c[q] = hier_corner_proj(t, q, N, M, fp);
    // The leaf's own 2D test: many leaves whose box the ray enters it misses.
    ++hit.subs;
    if (!hier_ray_in_segments(root.c, lo, hi, fp, root.tlb) || root.tlb > tbest) return false;
    // A small leaf is cheaper scanned cell by cell than descended (the 2D test of a
    // sub-triangle costs several cells' culling tests).
    if (t.s <= kHierScanLeaf) return hier_scan_cells(sc, f, t, lo, hi, fp, r, hit, tbest);
    detail::PointCache cache;
    const detail::LeafGrid lg = sc.leaf_grid(f, N);  // the face's constants once per leaf visit
    bool better = false;
    while (sp > 0) {
        if (stack[sp - 1].tlb > tbest) {
            --sp;
            continue;
        }
        const Sub u = stack[--sp];
        if (u.t.s == 1) {
            better |= hier_test_unit(lg, u.t, M, cache, r, hit, tbest);
        } else if (u.t.s % 2 == 1) {
            better |= hier_scan_cells(sc, f, u.t, lo, hi, fp, r, hit, tbest);
        } else {
            // Children corners are the corners and the edge midpoints (P, n affine).
            detail::CornerProj mid[3];
            for (int q = 0; q < 3; ++q)
                mid[q] = detail::midpoint(u.c[(q + 1) % 3], u.c[(q + 2) % 3]);
            // Children the ray can meet, nearest bound last on the stack.
            // Built in place on the stack, then ordered far to near.
            const int first = sp;
            for (int c = 0; c < 4; ++c) {
                ++hit.subs;
                Sub& x = stack[sp];
                for (int q = 0; q < 3; ++q)
                    x.c[q] = c == 3 ? mid[q] : (q == c ? u.c[c] : mid[3 - c - q]);
                if (!hier_ray_in_segments(x.c, lo, hi, fp, x.tlb) || x.tlb > tbest) continue;
                x.t = detail::hier_child(u.t, c);
                int k = sp++;
                while (k > first && stack[k - 1].tlb < stack[k].tlb) {
                    std::swap(stack[k - 1], stack[k]);
                    --k;
                }
            }
        }
    }
    return better;
}

}  // namespace detail

}  // namespace dispbench
