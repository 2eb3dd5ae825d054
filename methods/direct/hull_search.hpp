// Exact first hit of a ray against ONE base triangle's level-N micro-surface, with no stored
// data: an implicit quadtree over the face's barycentric grid, pruned by conservative boxes.
//
// Why it is exact. P and n are linear in the barycentrics, so every grid point of a
// sub-triangle of the grid is a convex combination of the sub-triangle's corner grid points,
// and its displaced point S = P + h n with h in [h_lo, h_hi] is a convex combination of the six
// prism corners (corner P + h_lo n, corner P + h_hi n). A micro-triangle is the convex hull of
// three such points, so it lies in the hull of the six corners whatever the normals do: twisted
// side walls, which let micro-triangles stick out of their cells' columns, cannot hide a hit.
// A ray that misses that hull (tested in the ray's sheared frame, with a margin for rounding)
// misses every micro-triangle of the node; leaves test their micro-triangle with the watertight
// test. Points snapped to a coarser
// neighbour's level (grid.hpp) lie on the face's edge within `reach` fine steps of their own
// position; boxes of nodes touching such an edge also take in that part of the edge's prism.
//
// Node coordinates: a sub-triangle of side s is "lower" (corners o + s e_m, o summing to N - s)
// or "upper" (inverted, corners o + s (1 - e_m), o summing to N - 2s). The root is a lower
// triangle of side 2^k >= N with its origin at (0, 0, N - 2^k): it covers the face, and nodes
// wholly outside the face are skipped (P and n extend linearly, so partial nodes stay bounded).
#pragma once
#include <algorithm>
#include <cmath>

#include "dispbench/grid.hpp"
#include "dispbench/hit.hpp"
#include "dispbench/ray.hpp"

namespace dispbench {

using HullHit = SurfaceHit;

namespace detail {

struct HullNode {
    int o[3];   // origin (see the header comment); components may be negative at the root
    int s;      // side length in cells
    bool upper;
    double tnear;
};

}  // namespace detail

// Whether the origin of the XY plane may lie in the convex hull of pts, conservatively: the
// hull misses the origin iff some line through the origin and a point p_i has every other
// point on one side of it or on it beyond the origin. Sides count only by more than the
// points' rounding eta could undo, so a ray that touches the true hull is never dropped.
inline bool hull_contains_origin(const Sheared* pts, int n, double eta) {
    for (int i = 0; i < n; ++i) {
        const double pi = std::fabs(pts[i].x) + std::fabs(pts[i].y);
        if (pi <= 4 * eta) return true;  // a corner on the ray
        bool pos = true, neg = true;
        for (int j = 0; j < n && (pos || neg); ++j) {
            if (j == i) continue;
            const double c = pts[i].x * pts[j].y - pts[i].y * pts[j].x;
            const double m = 2 * eta * (pi + std::fabs(pts[j].x) + std::fabs(pts[j].y));
            if (std::fabs(c) <= m) {
                // On the line: harmless only well beyond the origin, on p_i's side (a ruling
                // through the ray's origin puts both prism corners on one such line).
                if (pts[i].x * pts[j].x + pts[i].y * pts[j].y <= 8 * m) pos = neg = false;
                continue;
            }
            pos &= c > 0;
            neg &= c < 0;
        }
        if (pos || neg) return false;
    }
    return true;
}

struct HullSearch {
    const MeshView& m;
    const DispProgram& prog;
    const Ray& r;
    int64_t f;
    int N;
    double h_lo, h_hi;
    Sheared sp[3], sn[3];  // base corners (relative to the origin) and normals, sheared
    double eta;            // rounding of a sheared corner: far above the ulps, far below a cell
    int reach[3];          // snapped-point reach along the edge opposite each corner (0: none)
    FaceGrid grid;         // the face's constants for the grid points the search evaluates
    int64_t cells = 0, nodes = 0;

    // The six (or, with snapped edges, more) prism corners of a node are taken in the ray's
    // sheared frame (Sheared, ray.hpp).
    Sheared shear(const V3& a) const { return shear_vec(r, a); }

    HullSearch(const MeshView& mesh, const DispProgram& pr, const Ray& ray, int64_t face)
        : m(mesh), prog(pr), r(ray), f(face), N(mesh.N[face]), h_lo(mesh.h_lo[face]),
          h_hi(mesh.h_hi[face]), grid(mesh, pr, face, mesh.N[face]) {
        double scale = 0;
        const double hmax = std::max(std::fabs(h_lo), std::fabs(h_hi));
        for (int c = 0; c < 3; ++c) {
            const V3 p = m.p(m.corner(f, c)), n = m.n(m.corner(f, c));
            sp[c] = shear(p - r.o);
            sn[c] = shear(n);
            scale = std::max({scale, std::fabs(sp[c].x) + std::fabs(sp[c].y),
                              hmax * (std::fabs(sn[c].x) + std::fabs(sn[c].y)),
                              std::fabs(p.x) + std::fabs(p.y) + std::fabs(p.z) +
                                  std::fabs(r.o.x) + std::fabs(r.o.y) + std::fabs(r.o.z)});
            const int Ne = m.edge_N ? m.edge_N[3 * f + c] : N;
            reach[c] = Ne < N ? N / (2 * Ne) + 2 : 0;
        }
        eta = 4096 * 2.220446049250313e-16 * scale;
    }

    // The prism corners (h_lo and h_hi) over grid coordinates g, extended linearly outside
    // the face.
    void corners(double g0, double g1, double g2, Sheared* out) const {
        const double w0 = g0 / N, w1 = g1 / N, w2 = g2 / N;
        const double px = w0 * sp[0].x + w1 * sp[1].x + w2 * sp[2].x;
        const double py = w0 * sp[0].y + w1 * sp[1].y + w2 * sp[2].y;
        const double pz = w0 * sp[0].z + w1 * sp[1].z + w2 * sp[2].z;
        const double nx = w0 * sn[0].x + w1 * sn[1].x + w2 * sn[2].x;
        const double ny = w0 * sn[0].y + w1 * sn[1].y + w2 * sn[2].y;
        const double nz = w0 * sn[0].z + w1 * sn[1].z + w2 * sn[2].z;
        out[0] = {px + h_lo * nx, py + h_lo * ny, pz + h_lo * nz};
        out[1] = {px + h_hi * nx, py + h_hi * ny, pz + h_hi * nz};
    }

    static void corner(const detail::HullNode& nd, int q, int g[3]) {
        for (int a = 0; a < 3; ++a)
            g[a] = nd.upper ? nd.o[a] + (a == q ? 0 : nd.s) : nd.o[a] + (a == q ? nd.s : 0);
    }

    // Whether any point of the node lies in the face (all coordinates >= 0).
    static bool inside(const detail::HullNode& nd, int N) {
        if (nd.upper) return std::min({nd.o[0], nd.o[1], nd.o[2]}) + nd.s >= 0;
        return std::max(nd.o[0], 0) + std::max(nd.o[1], 0) + std::max(nd.o[2], 0) <= N;
    }

    // Whether the ray may meet a micro-triangle of the node before tbest; sets its lowest t.
    bool node_hit(detail::HullNode& nd, double tbest) const {
        Sheared pts[18];  // 6 corners + 4 per snapped edge
        int np = 0;
        int g[3];
        for (int q = 0; q < 3; ++q) {
            corner(nd, q, g);
            corners(g[0], g[1], g[2], pts + np);
            np += 2;
        }
        for (int e = 0; e < 3; ++e) {
            if (!reach[e] || nd.o[e] > 0) continue;
            // The node's span on edge e (coordinate e = 0), widened by the snapping reach.
            const int a = (e + 1) % 3, c = (e + 2) % 3;
            int amin = nd.upper ? N - nd.o[c] - nd.s : nd.o[a];
            int amax = nd.upper ? nd.o[a] + nd.s : N - nd.o[c];
            amin = std::max(0, amin - reach[e]);
            amax = std::min(N, amax + reach[e]);
            for (int av : {amin, amax}) {
                double h[3];
                h[e] = 0, h[a] = av, h[c] = N - av;
                corners(h[0], h[1], h[2], pts + np);
                np += 2;
            }
        }
        double zmin = INFINITY, zmax = -INFINITY;
        for (int i = 0; i < np; ++i) zmin = std::min(zmin, pts[i].z), zmax = std::max(zmax, pts[i].z);
        // Z is t only for points on the ray; |Sz| eta bounds the rounding of Z.
        const double ez = eta * (1 + std::fabs(r.Sz));
        if (zmax < r.tmin - ez || zmin > tbest + ez) return false;
        if (!hull_contains_origin(pts, np, eta)) return false;
        nd.tnear = zmin - ez;
        return true;
    }

    // Grid points already evaluated in this search, by coordinates: neighbouring cells share
    // corners, and a height can cost microseconds (multi-octave noise). Direct-mapped, on the
    // stack, so nothing is allocated per ray.
    static constexpr int kCache = 64;
    struct Slot {
        int i = -1, j = -1;
        GridPoint g;
    };
    Slot cache[kCache];
    int64_t evals = 0;

    const GridPoint& point(const int g[3]) {
        Slot& s = cache[(unsigned(g[0]) * 2654435761u + unsigned(g[1]) * 40503u) & (kCache - 1)];
        if (s.i != g[0] || s.j != g[1]) {
            s.i = g[0], s.j = g[1];
            s.g = grid.point(g[0], g[1], g[2]);
            ++evals;
        }
        return s.g;
    }

    // Tests the micro-triangle with grid corners g[0..2] (in the cell's corner order).
    void test_cell(const int g[3][3], HullHit& hit, double& tbest) {
        for (int q = 0; q < 3; ++q)
            for (int a = 0; a < 3; ++a)
                if (g[q][a] < 0) return;
        ++cells;
        const GridPoint c0 = point(g[0]), c1 = point(g[1]), c2 = point(g[2]);
        TriHit th;
        if (!intersect_triangle(r, c0.S, c1.S, c2.S, r.tmin, tbest, th)) return;
        tbest = th.t;
        hit.t = th.t;
        hit.prim = int32_t(f);
        hit.b = th.u * c0.bary[1] + th.v * c1.bary[1] + th.w * c2.bary[1];
        hit.c = th.u * c0.bary[2] + th.v * c1.bary[2] + th.w * c2.bary[2];
        hit.normal = normalize(cross(c1.S - c0.S, c2.S - c0.S));
    }

    // The node's single cell (s == 1), corners in the order direct's walk uses.
    void leaf(const detail::HullNode& nd, HullHit& hit, double& tbest) {
        int g[3][3];
        for (int q = 0; q < 3; ++q) corner(nd, q, g[q]);
        test_cell(g, hit, tbest);
    }

    // Children of a node of side 2h: three corner children of the node's kind and the
    // inverted centre child.
    static void children(const detail::HullNode& nd, detail::HullNode out[4]) {
        const int h = nd.s / 2;
        for (int q = 0; q < 3; ++q) {
            out[q].s = h;
            out[q].upper = nd.upper;
            for (int a = 0; a < 3; ++a)
                out[q].o[a] = nd.upper ? nd.o[a] + (a == q ? 0 : h) : nd.o[a] + (a == q ? h : 0);
        }
        out[3].s = h;
        out[3].upper = !nd.upper;
        for (int a = 0; a < 3; ++a) out[3].o[a] = nd.upper ? nd.o[a] + h : nd.o[a];
    }

    // Front-to-back search; lowers tbest and fills hit for every nearer micro-triangle hit.
    void run(HullHit& hit, double& tbest) {
        int S = 1;
        while (S < N) S *= 2;
        // Depth <= 31 levels with at most 3 deferred siblings each: 128 entries always suffice.
        detail::HullNode stack[128];
        int sp = 0;
        detail::HullNode root{{0, 0, N - S}, S, false, 0};
        ++nodes;
        if (!node_hit(root, tbest)) return;
        stack[sp++] = root;
        while (sp > 0) {
            const detail::HullNode nd = stack[--sp];
            if (nd.tnear > tbest) continue;
            if (nd.s == 1) {
                leaf(nd, hit, tbest);
                continue;
            }
            detail::HullNode ch[4];
            children(nd, ch);
            int order[4], k = 0;
            for (int q = 0; q < 4; ++q) {
                if (!inside(ch[q], N)) continue;
                ++nodes;
                if (node_hit(ch[q], tbest)) order[k++] = q;
            }
            // Far first, so the nearest child is popped next.
            std::sort(order, order + k,
                      [&](int a, int b) { return ch[a].tnear > ch[b].tnear; });
            for (int q = 0; q < k; ++q) stack[sp++] = ch[order[q]];
        }
    }
};

}  // namespace dispbench
