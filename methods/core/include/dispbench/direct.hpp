// Strategy A, the paper's direct column traversal (Smits, Shirley, Stark 2000): per base
// triangle whose shell the ray's line crosses, walk the level-N cells from the interval's
// entry to its exit and intersect each cell's one micro-triangle. No micro-triangle is stored.
//
// The walk follows the mixed-sign formulation of docs/algorithm.md, section 3: every grid
// point x has the side sign sigma(x) = n_x . (d x (P_x - o)) >= 0, computed from base points
// and normals only (canonically, see grid.hpp), so neighbouring cells and neighbouring faces
// take the same decision from the same numbers. In a cell with corners in winding order the
// ray leaves across the edge whose signs go (-, +) and enters across the one going (+, -).
//
// Exactness. The walk alone is exact where every cell's column is convex and holds its own
// micro-triangle: when the face's rulings are all parallel or all meet in one point at the same
// parameter (radial normals on a sphere); ShellScene::build marks those faces `walkable`. On
// every other face (any averaged vertex normals twist the walls, and a micro-triangle can then
// stick out of its column, or out of the face's shell) and wherever the side test carries no
// information (a ray through the rulings' common point), the face is searched exactly by
// hull_search.hpp instead. Both are counted in the stats.
#pragma once
#include <algorithm>
#include <cmath>

#include "dispbench/grid.hpp"
#include "hull_search.hpp"
#include "shell_scene.hpp"

namespace dispbench {

struct DirectHit {
    double t;
    int32_t prim;
    double b, c;  // base barycentrics of the hit
    V3 normal;    // unit geometric normal of the micro-triangle
    int32_t cells = 0, shells = 0, nodes = 0;
};

struct DirectStats {
    int64_t overruns = 0;         // walks cut by the step cap: a bug to report, never silent
    int64_t locate_fallbacks = 0; // entry cell not on the mixed-sign path: neighbours searched
    int64_t segment_scans = 0;    // walkable face whose side test was degenerate: searched exactly
    int64_t exact_faces = 0;      // faces searched exactly because their columns are not convex
};

namespace detail {

struct Corner {
    int g[3];         // grid coordinates, g[0] + g[1] + g[2] = N
    GridPoint pt;
    bool plus;        // sigma >= 0 (zero counts as +, one fixed way, so ties cannot leak)
    bool tiny;        // |sigma| at rounding level: the ray's line meets this ruling
    double proj;      // lowest t of the corner's shell segment projected on the ray
};

struct Cell {
    int idx[3];
    bool upper;
    Corner c[3];
};

struct Walker {
    const ShellScene& sc;
    const Ray& r;
    int64_t f;
    int N;
    double inv_dd, dd;
    double h_lo, h_hi;

    Corner corner(const int g[3]) const {
        Corner k;
        for (int q = 0; q < 3; ++q) k.g[q] = g[q];
        k.pt = grid_point(sc.mesh, sc.prog, f, N, g[0], g[1], g[2]);
        const V3 rel = k.pt.P - r.o;
        const double sigma = dot(k.pt.n, cross(r.d, rel));
        k.plus = sigma >= 0;
        k.tiny = sigma * sigma <= 1e-24 * dot(k.pt.n, k.pt.n) * dd * dot(rel, rel);
        double base = dot(rel, r.d), slope = dot(k.pt.n, r.d);
        // The corner's shell segment, and S itself (off that segment on a level transition).
        k.proj = std::min(base + std::min(h_lo * slope, h_hi * slope), dot(k.pt.S - r.o, r.d)) *
                 inv_dd;
        return k;
    }

    void make_cell(Cell& cell, int i, int j, int k, bool upper) const {
        cell.idx[0] = i, cell.idx[1] = j, cell.idx[2] = k;
        cell.upper = upper;
        for (int m = 0; m < 3; ++m) {
            int g[3] = {i, j, k};
            if (upper) {
                for (int q = 0; q < 3; ++q) g[q] += (q == m) ? 0 : 1;
            } else {
                g[m] += 1;
            }
            cell.c[m] = corner(g);
        }
    }

    // All three corner rulings meet the line (they are concurrent on it, e.g. a ray through
    // the centre of a sphere with radial normals): the side test carries no information.
    static bool degenerate(const Cell& c) { return c.c[0].tiny && c.c[1].tiny && c.c[2].tiny; }

    static bool mixed(const Cell& c) {
        return !(c.c[0].plus == c.c[1].plus && c.c[1].plus == c.c[2].plus);
    }
    // Corner opposite the exit edge (signs (-, +) in winding order), or -1.
    static int exit_corner(const Cell& c) {
        for (int m = 0; m < 3; ++m)
            if (!c.c[(m + 1) % 3].plus && c.c[(m + 2) % 3].plus) return m;
        return -1;
    }
    static int entry_corner(const Cell& c) {
        for (int m = 0; m < 3; ++m)
            if (c.c[(m + 1) % 3].plus && !c.c[(m + 2) % 3].plus) return m;
        return -1;
    }
    // A lower cell's edge opposite corner m lies on the base triangle's boundary iff idx[m]==0.
    static bool has_neighbor(const Cell& c, int m) { return c.upper || c.idx[m] > 0; }

    // Steps across the edge opposite corner m: the far corner is the reflection of corner m,
    // the two shared corners are reused (one new displacement evaluation per step).
    void step(Cell& c, int m) const {
        int m1 = (m + 1) % 3, m2 = (m + 2) % 3;
        int g[3];
        for (int q = 0; q < 3; ++q) g[q] = c.c[m1].g[q] + c.c[m2].g[q] - c.c[m].g[q];
        if (c.upper) {
            c.idx[m] += 1;
        } else {
            c.idx[m] -= 1;
        }
        c.upper = !c.upper;
        std::swap(c.c[m1], c.c[m2]);
        c.c[m] = corner(g);
    }

    Cell neighbor(const Cell& c, int m) const {
        Cell n = c;
        step(n, m);
        return n;
    }

    static double lower_bound(const Cell& c) {
        return std::min(c.c[0].proj, std::min(c.c[1].proj, c.c[2].proj));
    }
    static bool same(const Cell& a, const Cell& b) {
        return a.upper == b.upper && a.idx[0] == b.idx[0] && a.idx[1] == b.idx[1] &&
               a.idx[2] == b.idx[2];
    }

    // The cell containing barycentrics (a, b, c), clamped into the grid.
    void locate(const double bary_in[3], int out[3], bool& upper) const {
        double w[3], s = 0;
        for (int q = 0; q < 3; ++q) s += (w[q] = std::max(0.0, bary_in[q]));
        double frac[3];
        int sum = 0;
        for (int q = 0; q < 3; ++q) {
            double x = (s > 0 ? w[q] / s : 1.0 / 3) * N;
            int v = std::clamp(int(std::floor(x)), 0, N - 1);
            out[q] = v;
            frac[q] = x - v;
            sum += v;
        }
        while (sum > N - 1) {  // a grid vertex: any lower cell touching it
            int q = (out[0] > 0) ? 0 : (out[1] > 0 ? 1 : 2);
            --out[q], --sum;
        }
        while (sum < N - 2) {  // rounding below the grid: round up the largest fractions
            int q = (frac[0] >= frac[1] && frac[0] >= frac[2]) ? 0 : (frac[1] >= frac[2] ? 1 : 2);
            ++out[q], ++sum;
            frac[q] = -1;
        }
        upper = (sum == N - 2);
    }

    // Intersects the cell's micro-triangle; true if it gave a nearer hit.
    bool test(const Cell& c, DirectHit& hit, double& tbest) const {
        ++hit.cells;
        TriHit th;
        if (!intersect_triangle(r, c.c[0].pt.S, c.c[1].pt.S, c.c[2].pt.S, r.tmin, tbest, th))
            return false;
        tbest = th.t;
        hit.t = th.t;
        hit.prim = int32_t(f);
        const double wq[3] = {th.u, th.v, th.w};
        double bb = 0, bc = 0;
        for (int m = 0; m < 3; ++m) {
            bb += wq[m] * c.c[m].pt.bary[1];
            bc += wq[m] * c.c[m].pt.bary[2];
        }
        hit.b = bb;
        hit.c = bc;
        hit.normal = normalize(cross(c.c[1].pt.S - c.c[0].pt.S, c.c[2].pt.S - c.c[0].pt.S));
        return true;
    }

    // On an edge towards a coarser neighbour the strip's edge points are snapped along the edge
    // (grid.hpp), by up to N / (2 Ne) cells: test the strip cells within that reach.
    bool test_strip(const Cell& c, int m, int Ne, DirectHit& hit, double& tbest) const {
        const int a = (m + 1) % 3, b = (m + 2) % 3, reach = N / (2 * Ne) + 2;
        bool better = false;
        for (int s = -reach; s <= reach; ++s) {
            for (int up = 0; up < 2; ++up) {
                // Strip cells have index m = 0 and the others summing to N - 1 (lower) or
                // N - 2 (upper); a lower and an upper cell of the strip share index a.
                int g[3];
                g[m] = 0;
                g[a] = c.idx[a] + s;
                g[b] = N - 1 - up - g[a];
                if (g[a] < 0 || g[b] < 0 || (s == 0 && up == int(c.upper))) continue;
                Cell k;
                make_cell(k, g[0], g[1], g[2], up == 1);
                better |= test(k, hit, tbest);
            }
        }
        return better;
    }

    // The cell's own micro-triangle, and the snapped strip cells that can reach into its column
    // along a base edge towards a coarser neighbour. True if the cell's own micro-triangle gave
    // the nearer hit and lies in its column (no snapped corner), so the hit point is in this
    // column.
    bool test_with_border(const Cell& c, DirectHit& hit, double& tbest) const {
        bool own = test(c, hit, tbest);
        for (int m = 0; m < 3; ++m) {
            if (c.idx[m] != 0) continue;
            const int Ne = sc.mesh.edge_N ? sc.mesh.edge_N[3 * f + m] : N;
            if (Ne < N) {
                own = false;
                test_strip(c, m, Ne, hit, tbest);
            }
        }
        return own;
    }

    // One inside interval of a walkable face's shell, from the cell at its entry to one past
    // its exit. Columns are convex and disjoint and each holds its own micro-triangle, so they
    // are visited in ray order: a hit on the current cell's own micro-triangle lies in its
    // column, nearer than anything in later columns (snapped strip triangles reaching back in
    // were tested with it), and ends the walk; so does a cell whose lower bound passes the best
    // t. Returns false when the side test cannot lead the walk: the caller searches the face
    // exactly instead.
    bool walk(const Crossing& in, const Crossing& out, DirectHit& hit, double& tbest,
              DirectStats& st) const {
        Cell cell, end;
        int gi[3];
        bool up;
        locate(in.bary, gi, up);
        make_cell(cell, gi[0], gi[1], gi[2], up);
        locate(out.bary, end.idx, end.upper);

        if (degenerate(cell)) return false;
        if (!mixed(cell)) {
            // Rounding put the entry in a cell the ray's path only grazes: look around it.
            ++st.locate_fallbacks;
            test_with_border(cell, hit, tbest);
            bool found = false;
            for (int m = 0; m < 3 && !found; ++m) {
                if (!has_neighbor(cell, m)) continue;
                Cell nb = neighbor(cell, m);
                if (mixed(nb)) cell = nb, found = true;
            }
            for (int m = 0; m < 3 && !found; ++m) {
                if (!has_neighbor(cell, m)) continue;
                Cell nb = neighbor(cell, m);
                for (int m2 = 0; m2 < 3 && !found; ++m2) {
                    if (!has_neighbor(nb, m2)) continue;
                    Cell nb2 = neighbor(nb, m2);
                    if (mixed(nb2)) cell = nb2, found = true;
                }
            }
            if (!found) return false;
        }
        // The cell before the entry cell: the entry barycentrics are rounded, and the interval
        // may begin a cell early or late.
        const int back = entry_corner(cell);
        if (has_neighbor(cell, back)) test_with_border(neighbor(cell, back), hit, tbest);

        const int cap = 2 * N + 8;
        int after_end = -1;
        for (int steps = 0;; ++steps) {
            if (steps > cap) {
                ++st.overruns;  // reported as a bug; the face is still searched exactly
                return false;
            }
            if (lower_bound(cell) > tbest) return true;  // nothing later along the path is nearer
            if (test_with_border(cell, hit, tbest)) return true;
            if (after_end == 0) return true;
            if (same(cell, end)) after_end = 0;  // test one cell past the exit cell, then stop
            const int m = exit_corner(cell);
            if (!has_neighbor(cell, m)) return true;  // the path leaves the base triangle
            step(cell, m);
        }
    }
};

}  // namespace detail

// The exact search of face f (hull_search.hpp), folded into the ray's hit and counters.
inline void search_face(const ShellScene& sc, const Ray& r, int64_t f, DirectHit& hit,
                        double& tbest) {
    HullSearch hs(sc.mesh, sc.prog, r, f);
    HullHit hh{hit.t, hit.prim, hit.b, hit.c, hit.normal};
    hs.run(hh, tbest);
    hit.t = hh.t, hit.prim = hh.prim, hit.b = hh.b, hit.c = hh.c, hit.normal = hh.normal;
    hit.cells += int32_t(hs.cells);
    hit.nodes += int32_t(hs.nodes);
}

// First hit of one ray over all base triangles (front to back through the BVH).
inline void trace_direct_ray(const ShellScene& sc, const Ray& r, DirectHit& hit,
                             DirectStats& st) {
    hit.t = INFINITY;
    hit.prim = -1;
    hit.b = hit.c = 0;
    hit.normal = V3(0, 0, 0);
    hit.cells = hit.shells = hit.nodes = 0;
    // Hits in the closed interval [t_min, t_max] (README): the tests below are t < t_best.
    double tbest = std::nextafter(r.tmax, INFINITY);
    const double inv_dd = 1.0 / dot(r.d, r.d);
    sc.bvh.traverse(r, tbest, [&](int32_t f, double& tb) {
        if (!sc.walkable[f]) {
            ++st.exact_faces;
            ++hit.shells;
            search_face(sc, r, f, hit, tb);
            return;
        }
        ShellTri s = shell_tri(sc.mesh, f);
        ShellIntervals iv = line_shell(r, s);
        detail::Walker w{sc, r, f, sc.mesh.N[f], inv_dd, 1.0 / inv_dd, s.h_lo, s.h_hi};
        for (int q = 0; q < iv.count; ++q) {
            if (iv.out[q].t < r.tmin || iv.in[q].t > tb) continue;
            ++hit.shells;
            if (!w.walk(iv.in[q], iv.out[q], hit, tb, st)) {
                ++st.segment_scans;
                search_face(sc, r, f, hit, tb);
                return;
            }
        }
    });
}

}  // namespace dispbench
