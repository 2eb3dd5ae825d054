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
#include "dispbench/hit.hpp"
#include "dispbench/shell_scene.hpp"
#include "hull_search.hpp"

namespace dispbench {

// The normal is the micro-triangle's unit geometric normal.
struct DirectHit : SurfaceHit {
    int32_t cells = 0, shells = 0, nodes = 0;
};

struct DirectStats {
    int64_t overruns = 0;         // walks cut by the step cap: a bug to report, never silent
    int64_t locate_fallbacks = 0; // entry cell not on the mixed-sign path: neighbours searched
    int64_t segment_scans = 0;    // walkable face whose side test was degenerate: searched exactly
    int64_t exact_faces = 0;      // faces searched exactly because their columns are not convex
};

namespace detail {

// A cell corner as the walk keeps it: what the side test, the step, the lower bound and the
// micro-triangle test read, with its displaced point already in the ray's sheared frame (a cell
// shares two corners with the previous one, so each is transformed once). P and n are read
// only where the corner is made.
struct Corner {
    int g[3];         // grid coordinates, g[0] + g[1] + g[2] = N
    bool plus;        // sigma >= 0 (zero counts as +, one fixed way, so ties cannot leak)
    bool tiny;        // |sigma| at rounding level: the ray's line meets this corner's ruling
    double proj;      // lowest t of the corner's shell segment projected on the ray
    V3 S;             // displaced point
    Sheared sh;       // S in the ray's sheared frame (the watertight test's)
};

constexpr int kNext[3] = {1, 2, 0}, kPrev[3] = {2, 0, 1};

// The corner m whose opposite edge goes (-, +) in winding order (exit) or (+, -) (entry), from
// the three signs as bits (bit m: corner m is +), or -1.
constexpr int side_change(int signs, bool exit) {
    for (int m = 0; m < 3; ++m) {
        const bool a = (signs >> kNext[m]) & 1, b = (signs >> kPrev[m]) & 1;
        if (exit ? (!a && b) : (a && !b)) return m;
    }
    return -1;
}
constexpr int8_t kExit[8] = {side_change(0, true), side_change(1, true), side_change(2, true),
                             side_change(3, true), side_change(4, true), side_change(5, true),
                             side_change(6, true), side_change(7, true)};
constexpr int8_t kEntry[8] = {side_change(0, false), side_change(1, false),
                              side_change(2, false), side_change(3, false),
                              side_change(4, false), side_change(5, false),
                              side_change(6, false), side_change(7, false)};

// Corners in winding order are c[slot[0]], c[slot[1]], c[slot[2]]: a step reorders two slot
// indices instead of moving two corners.
struct Cell {
    int idx[3];
    bool upper;
    int slot[3];
    Corner c[3];
    const Corner& at(int m) const { return c[slot[m]]; }
    int signs() const { return int(at(0).plus) | int(at(1).plus) << 1 | int(at(2).plus) << 2; }
};

struct Walker {
    const Ray& r;
    FaceGrid grid;  // face f's level-N grid (grid.hpp), its constants read once per face
    int N;
    double inv_dd, dd;
    double h_lo, h_hi;

    Walker(const ShellScene& sc, const Ray& ray, int64_t f, double inv_dd_, double lo,
           double hi)
        : r(ray), grid(sc.mesh, sc.prog, f, sc.mesh.N[f]), N(sc.mesh.N[f]), inv_dd(inv_dd_),
          dd(1.0 / inv_dd_), h_lo(lo), h_hi(hi) {}

    // Makes the corner at grid coordinates g.
    void corner(const int g[3], Corner& k) const {
        for (int q = 0; q < 3; ++q) k.g[q] = g[q];
        V3 P, n, S;
        grid.place(g[0], g[1], g[2], P, n, S);
        const V3 rel = P - r.o;
        const double sigma = dot(n, cross(r.d, rel));
        k.plus = sigma >= 0;
        k.tiny = sigma * sigma <= 1e-24 * dot(n, n) * dd * dot(rel, rel);
        double base = dot(rel, r.d), slope = dot(n, r.d);
        // The corner's shell segment, and S itself (off that segment on a level transition).
        k.proj = std::min(base + std::min(h_lo * slope, h_hi * slope), dot(S - r.o, r.d)) *
                 inv_dd;
        k.S = S;
        k.sh = shear_point(r, S);
    }

    // `degenerate` (if asked for): all three corner rulings meet the line (they are
    // concurrent on it, e.g. a ray through the centre of a sphere with radial normals), so the
    // side test carries no information.
    void make_cell(Cell& cell, int i, int j, int k, bool upper,
                   bool* degenerate = nullptr) const {
        cell.idx[0] = i, cell.idx[1] = j, cell.idx[2] = k;
        cell.upper = upper;
        for (int m = 0; m < 3; ++m) {
            int g[3] = {i, j, k};
            if (upper) {
                for (int q = 0; q < 3; ++q) g[q] += (q == m) ? 0 : 1;
            } else {
                g[m] += 1;
            }
            cell.slot[m] = m;
            corner(g, cell.c[m]);
        }
        if (degenerate) *degenerate = cell.c[0].tiny && cell.c[1].tiny && cell.c[2].tiny;
    }

    static bool mixed(const Cell& c) { return c.signs() != 0 && c.signs() != 7; }
    // Corner opposite the exit edge (signs (-, +) in winding order), or -1.
    static int exit_corner(const Cell& c) { return kExit[c.signs()]; }
    static int entry_corner(const Cell& c) { return kEntry[c.signs()]; }
    // A lower cell's edge opposite corner m lies on the base triangle's boundary iff idx[m]==0.
    static bool has_neighbor(const Cell& c, int m) { return c.upper || c.idx[m] > 0; }

    // Steps across the edge opposite corner m: the far corner is the reflection of corner m,
    // the two shared corners are reused (one new displacement evaluation per step).
    void step(Cell& c, int m) const {
        const int m1 = kNext[m], m2 = kPrev[m];
        const Corner &a = c.at(m), &b1 = c.at(m1), &b2 = c.at(m2);
        int g[3];
        for (int q = 0; q < 3; ++q) g[q] = b1.g[q] + b2.g[q] - a.g[q];
        if (c.upper) {
            c.idx[m] += 1;
        } else {
            c.idx[m] -= 1;
        }
        c.upper = !c.upper;
        std::swap(c.slot[m1], c.slot[m2]);
        corner(g, c.c[c.slot[m]]);
    }

    Cell neighbor(const Cell& c, int m) const {
        Cell n = c;
        step(n, m);
        return n;
    }

    static double lower_bound(const Cell& c) {
        return std::min(c.at(0).proj, std::min(c.at(1).proj, c.at(2).proj));
    }
    static bool same(const Cell& a, const Cell& b) {
        return a.upper == b.upper && a.idx[0] == b.idx[0] && a.idx[1] == b.idx[1] &&
               a.idx[2] == b.idx[2];
    }

    // The cell containing barycentrics (a, b, c), clamped into the grid.
    // `depth` (if asked for): how far inside the cell the point lies, in grid steps from its
    // nearest edge, or -1 where the point had to be moved into the grid.
    void locate(const double bary_in[3], int out[3], bool& upper, double* depth = nullptr) const {
        double w[3], s = 0;
        for (int q = 0; q < 3; ++q) s += (w[q] = std::max(0.0, bary_in[q]));
        double frac[3];
        int sum = 0;
        bool clamped = false;
        for (int q = 0; q < 3; ++q) {
            double x = (s > 0 ? w[q] / s : 1.0 / 3) * N;
            const int fl = int(std::floor(x));
            int v = std::clamp(fl, 0, N - 1);
            clamped |= v != fl;
            out[q] = v;
            frac[q] = x - v;
            sum += v;
        }
        if (depth) {
            *depth = -1;
            if (!clamped && sum == N - 1)  // lower cell: x_q >= out_q
                *depth = std::min({frac[0], frac[1], frac[2]});
            else if (!clamped && sum == N - 2)  // upper cell: x_q <= out_q + 1
                *depth = std::min({1 - frac[0], 1 - frac[1], 1 - frac[2]});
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
        const Corner &A = c.at(0), &B = c.at(1), &C = c.at(2);
        if (!intersect_sheared(A.sh, B.sh, C.sh, r.tmin, tbest, th)) return false;
        tbest = th.t;
        hit.t = th.t;
        hit.prim = int32_t(grid.f);
        // Base barycentrics of the corners as grid_point gives them (steps times 1/N).
        const double wq[3] = {th.u, th.v, th.w};
        double bb = 0, bc = 0;
        for (int m = 0; m < 3; ++m) {
            bb += wq[m] * (c.at(m).g[1] * grid.invN);
            bc += wq[m] * (c.at(m).g[2] * grid.invN);
        }
        hit.b = bb;
        hit.c = bc;
        hit.normal = normalize(cross(B.S - A.S, C.S - A.S));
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
        if (!grid.coarser_edge) return own;
        for (int m = 0; m < 3; ++m) {
            if (c.idx[m] != 0) continue;
            const int Ne = grid.Ne[m];
            if (Ne < N) {
                own = false;
                test_strip(c, m, Ne, hit, tbest);
            }
        }
        return own;
    }

    // test_with_border, and where the line meets a corner's ruling (within rounding) the other
    // cells of that grid point's fan too. The side test cannot order the columns that meet
    // only along that ruling, and the watertight test accepts a ray through the shared
    // displaced point in one micro-triangle of the fan only: it may be one the walk's path
    // skips. `fan` remembers the last fan searched, since consecutive cells share it.
    bool test_cell(const Cell& c, DirectHit& hit, double& tbest, int fan[3]) const {
        if (test_with_border(c, hit, tbest)) return true;
        if (c.c[0].tiny | c.c[1].tiny | c.c[2].tiny) test_fans(c, hit, tbest, fan);
        return false;
    }

    __attribute__((noinline)) void test_fans(const Cell& c, DirectHit& hit, double& tbest,
                                             int fan[3]) const {
        for (int m = 0; m < 3; ++m) {
            const Corner& k = c.at(m);
            if (!k.tiny || (k.g[0] == fan[0] && k.g[1] == fan[1] && k.g[2] == fan[2])) continue;
            for (int q = 0; q < 3; ++q) fan[q] = k.g[q];
            test_fan(c, k.g, hit, tbest);
        }
    }

    // The cells around grid point g but c: lower cells g - e_m, upper cells g - (1,1,1) + e_m.
    void test_fan(const Cell& c, const int g[3], DirectHit& hit, double& tbest) const {
        for (int up = 0; up < 2; ++up) {
            for (int m = 0; m < 3; ++m) {
                int idx[3];
                bool ok = true;
                for (int q = 0; q < 3; ++q) {
                    idx[q] = up ? g[q] - 1 + (q == m) : g[q] - (q == m);
                    ok &= idx[q] >= 0;
                }
                if (!ok) continue;
                Cell k;
                k.idx[0] = idx[0], k.idx[1] = idx[1], k.idx[2] = idx[2];
                k.upper = up == 1;
                if (same(k, c)) continue;
                make_cell(k, idx[0], idx[1], idx[2], up == 1);
                test_with_border(k, hit, tbest);
            }
        }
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
        int fan[3] = {-1, -1, -1};
        int gi[3];
        bool up;
        double depth;
        locate(in.bary, gi, up, &depth);
        bool degenerate;
        make_cell(cell, gi[0], gi[1], gi[2], up, &degenerate);
        locate(out.bary, end.idx, end.upper);

        if (degenerate) return false;
        const bool found_at_once = mixed(cell);
        if (!found_at_once) {
            // Rounding put the entry in a cell the ray's path only grazes: look around it.
            ++st.locate_fallbacks;
            test_cell(cell, hit, tbest, fan);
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
        // may begin a cell early or late. Not where the entry point lies well inside the entry
        // cell (millions of times its rounding): the line then crosses into the entry cell's
        // convex column before it enters the shell, so it meets the cell before only outside
        // the shell, where no micro-triangle of that cell lies (snapped strips excepted).
        const bool entry_inside = found_at_once && depth > 1e-6 && !grid.coarser_edge;
        const int back = entry_corner(cell);
        if (!entry_inside && has_neighbor(cell, back))
            test_cell(neighbor(cell, back), hit, tbest, fan);

        const int cap = 2 * N + 8;
        int after_end = -1;
        for (int steps = 0;; ++steps) {
            if (steps > cap) {
                ++st.overruns;  // reported as a bug; the face is still searched exactly
                return false;
            }
            if (lower_bound(cell) > tbest) return true;  // nothing later along the path is nearer
            if (test_cell(cell, hit, tbest, fan)) return true;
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
    hs.run(hit, tbest);  // the SurfaceHit part of hit, in place
    hit.cells += int32_t(hs.cells);
    hit.nodes += int32_t(hs.nodes);
}

// First hit of one ray over all base triangles (front to back through the BVH).
inline void trace_direct_ray(const ShellScene& sc, const Ray& r, DirectHit& hit,
                             DirectStats& st) {
    double tbest = start_hit(hit, r);
    const double inv_dd = 1.0 / dot(r.d, r.d);
    const double o1 = std::fabs(r.o.x) + std::fabs(r.o.y) + std::fabs(r.o.z);
    sc.bvh.traverse(r, tbest, [&](int32_t f, double& tb) {
        // Most faces whose box the ray meets are missed: the four slabs around the shell
        // (shell_scene.hpp) tell most of them apart before the shell's five surfaces or the
        // exact search are set up.
        if (!sc.slabs[f].may_meet(r, o1, tb)) return;
        if (!sc.walkable[f]) {
            ++st.exact_faces;
            ++hit.shells;
            search_face(sc, r, f, hit, tb);
            return;
        }
        ShellTri s = shell_tri(sc.mesh, f);
        ShellIntervals iv = line_shell(r, s);
        if (iv.count == 0) return;
        detail::Walker w(sc, r, f, inv_dd, s.h_lo, s.h_hi);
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
