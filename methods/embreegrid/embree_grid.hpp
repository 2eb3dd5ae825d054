// `embreegrid`: the level-N micro-surface as Embree 3 grid primitives (RTC_GEOMETRY_TYPE_GRID),
// the compressed-grid representation (Benthin, Vaidyanathan and Woop, EG 2021).
//
// The mapping. Write a level-N point (i, j, k), i + j + k = N, as the lattice point
// (p, q) = (j, k), so the face is the lattice triangle p, q >= 0, p + q <= N. tessellate.hpp's
// lower cell (i, j, k) (i + j + k = N - 1) is then the triangle (p, q), (p + 1, q), (p, q + 1),
// and its upper cell (i + j + k = N - 2) the triangle (p + 1, q + 1), (p, q + 1), (p + 1, q):
// the unit square at (p, q) split along its diagonal (p + 1, q)-(p, q + 1). An Embree grid
// quad at (x, y) is split into the triangles v0 v1 v3 and v2 v3 v1 (v0 = (x, y), v1 = (x + 1, y),
// v2 = (x + 1, y + 1), v3 = (x, y + 1): RTC_GEOMETRY_TYPE_GRID is handled as RTC_GEOMETRY_TYPE_QUAD,
// and subgrid_intersector_*.h in Embree 3.13 tests those two triangles), i.e. along the same
// diagonal. So with x = p and y = q every Embree grid triangle is one of our micro-triangles
// with its corners in the cell's own order, first triangle = lower cell, second = upper cell.
//
// Covering the lattice triangle T(n) (legs n) by rectangles, exactly once: T(n) is the
// rectangle [0, a] x [0, n - a] (a = n / 2, its corner (a, n - a) on the hypotenuse), plus
// T(n - a) at (a, 0) and T(a) at (0, n - a) (the three meet only in points), recursively, down
// to T(1) and T(2), which are stored as 2x2 and 3x3 vertex grids whose points beyond the
// hypotenuse (x + y > n) are collapsed onto it, (x, y) -> (x, n - x): every quad triangle with
// such a vertex then has two equal vertices (zero area: Embree's documented way to encode a
// triangle as a quad, "can never get hit"), and every real one keeps its corners. A T(2)
// leaf is one Embree sub-grid of 2x2 quads holding 4 micro-triangles in 8 slots; T(N) takes
// 2N - 1 grids or fewer and wastes (per leaf) 4 slots per 4 triangles on the bottom level
// only: about 3 % of the slots at N = 64. Each grid holds its own copy of its vertices (the
// copies of a shared point are the same float32 numbers, grid_point's, so edges between grids
// and between faces are bitwise the same segments, as pretess's welded ones).
//
// Hit mapping. Embree reports the grid (primID) and the grid-wide (u, v) in [0, 1]; (u w, v h)
// gives the quad and the position in it, so the triangle (fu + fv <= 1: the first), hence the
// micro-triangle id of tessellate.hpp's numbering. Near a quad's diagonal or side, the float32
// (u, v) may name the neighbouring micro-triangle; the double refinement (micro_hit) on it then
// clamps to the shared edge, so t stays within float32 error of the hit.
#pragma once
#include <cstring>

#include "embree_device.hpp"

namespace dispbench::embree {

// One Embree grid of a face: its lattice origin (p0, q0), its size in quads (w, h), and
// whether it is a collapsed T(n) leaf (n = w = h).
struct GridPatch {
    int32_t face;
    int32_t p0, q0, w, h;
    int32_t leaf;  // 1: a T(w) leaf whose points beyond the hypotenuse are collapsed
};

namespace grid_detail {

// The grids covering the lattice triangle T(n) at (p0, q0), in a fixed order.
template <class Emit>
void cover(int n, int p0, int q0, Emit&& emit) {
    if (n <= 0) return;
    if (n <= 2) {
        emit(p0, q0, n, n, true);
        return;
    }
    const int a = n / 2;
    emit(p0, q0, a, n - a, false);
    cover(n - a, p0 + a, q0, emit);
    cover(a, p0, q0 + n - a, emit);
}

inline int64_t grid_vertices(int w, int h) { return int64_t(w + 1) * (h + 1); }

}  // namespace grid_detail

class GridKernel {
public:
    GridKernel(const MeshView& m, const DispProgram& prog, bool robust, bool compact,
               int quality, bool refine, int64_t budget, int threads)
        : mesh_(m), prog_(prog), refine_(refine), dev_(budget),
          scene_(dev_, SceneOptions{robust, compact, quality}) {
        const int64_t F = m.num_faces;
        face_offset_.resize(size_t(F + 1));
        std::vector<int64_t> grid_first(size_t(F + 1)), vert_first(size_t(F + 1));
        face_offset_[0] = grid_first[0] = vert_first[0] = 0;
        for (int64_t f = 0; f < F; ++f) {
            const int N = m.N[f];
            int64_t grids = 0, verts = 0;
            grid_detail::cover(N, 0, 0, [&](int, int, int w, int h, bool) {
                ++grids;
                verts += grid_detail::grid_vertices(w, h);
            });
            face_offset_[size_t(f + 1)] = face_offset_[size_t(f)] + int64_t(N) * N;
            grid_first[size_t(f + 1)] = grid_first[size_t(f)] + grids;
            vert_first[size_t(f + 1)] = vert_first[size_t(f)] + verts;
        }
        num_grids_ = grid_first[size_t(F)];
        num_vertices_ = vert_first[size_t(F)];
        if (num_vertices_ > int64_t(UINT32_MAX) || num_grids_ > int64_t(UINT32_MAX))
            throw std::length_error("embreegrid: more than 2^32 - 1 grid vertices or grids");
        patches_.resize(size_t(num_grids_));

        RTCGeometry g = rtcNewGeometry(dev_.get(), RTC_GEOMETRY_TYPE_GRID);
        dev_.check("rtcNewGeometry");
        rtcSetGeometryBuildQuality(g, build_quality(quality));
        auto* vb = static_cast<float*>(rtcSetNewGeometryBuffer(
            g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float),
            size_t(num_vertices_)));
        auto* gb = static_cast<RTCGrid*>(rtcSetNewGeometryBuffer(
            g, RTC_BUFFER_TYPE_GRID, 0, RTC_FORMAT_GRID, sizeof(RTCGrid), size_t(num_grids_)));
        if (!vb || !gb) {
            rtcReleaseGeometry(g);
            dev_.check("rtcSetNewGeometryBuffer");
            throw std::bad_alloc();
        }
        // Faces are the work items, about 4096 micro-triangles a chunk.
        const int64_t mean = std::max<int64_t>(1, face_offset_[size_t(F)] / std::max<int64_t>(1, F));
        parallel_for(F, threads, [&](int64_t fb, int64_t fe, int) {
            for (int64_t f = fb; f < fe; ++f) {
                const int N = m.N[f];
                const FaceGrid fg(m, prog, f, N);
                int64_t gi = grid_first[size_t(f)], vi = vert_first[size_t(f)];
                grid_detail::cover(N, 0, 0, [&](int p0, int q0, int w, int h, bool leaf) {
                    patches_[size_t(gi)] = {int32_t(f), p0, q0, w, h, leaf ? 1 : 0};
                    RTCGrid& rg = gb[gi];
                    rg.startVertexID = unsigned(vi);
                    rg.stride = unsigned(w + 1);
                    rg.width = static_cast<unsigned short>(w + 1);
                    rg.height = static_cast<unsigned short>(h + 1);
                    for (int y = 0; y <= h; ++y)
                        for (int x = 0; x <= w; ++x) {
                            // Beyond a leaf's hypotenuse: the point straight below it on the
                            // hypotenuse (x <= n always).
                            const int yy = (leaf && x + y > w) ? w - x : y;
                            const int p = p0 + x, q = q0 + yy;
                            const GridPoint pt = fg.point(N - p - q, p, q);
                            float* o = vb + 3 * vi++;
                            o[0] = float(pt.S.x), o[1] = float(pt.S.y), o[2] = float(pt.S.z);
                        }
                    ++gi;
                });
            }
        }, std::max<int64_t>(1, 4096 / mean));
        scene_.attach(g);
        scene_.commit();
    }

    bool map(const Ray& r, const RawHit& raw, MappedHit& h) const {
        if (int64_t(raw.prim) >= num_grids_) return false;
        const GridPatch& g = patches_[raw.prim];
        const int N = mesh_.N[g.face];
        // The hit's lattice position inside the grid (local), kept inside the grid and, for a
        // leaf, on or below its hypotenuse (float32 rounding only moves it there).
        double X = std::min(std::max(double(raw.u), 0.0), 1.0) * g.w;
        double Y = std::min(std::max(double(raw.v), 0.0), 1.0) * g.h;
        if (g.leaf && X + Y > g.w) {
            const double s = 0.5 * (X + Y - g.w);
            X = std::max(0.0, X - s);
            Y = std::max(0.0, Y - s);
        }
        int x = std::min(int(X), g.w - 1), y = std::min(int(Y), g.h - 1);
        double fu = X - x, fv = Y - y;
        bool lower = fu + fv <= 1.0;
        if (g.leaf) {
            // A leaf's cells beyond the hypotenuse are degenerate: the real neighbour instead.
            if (x + y >= g.w) {
                if (x > 0) --x, fu += 1.0;
                else --y, fv += 1.0;
                lower = true;
            }
            if (x + y == g.w - 1) lower = true;
        }
        const int p = g.p0 + x, q = g.q0 + y;
        const int i = lower ? N - 1 - p - q : N - 2 - p - q;
        if (i < 0 || p < 0 || q < 0) return false;
        const int64_t local = row_start(N, i) + 2 * int64_t(p) + (lower ? 0 : 1);
        const int64_t id = face_offset_[size_t(g.face)] + local;
        const double w1 = lower ? fu : 1.0 - fu, w2 = lower ? fv : 1.0 - fv;
        return map_micro(mesh_, prog_, face_offset_.data(), refine_, r, id, w1, w2, raw, h);
    }

    RTCScene scene() const { return scene_.get(); }
    const Device& device() const { return dev_; }
    int64_t micro_triangles() const { return face_offset_.back(); }
    int64_t grids() const { return num_grids_; }
    int64_t grid_vertices() const { return num_vertices_; }
    // Embree's measured bytes (its copy of the vertices and grids, and its BVH) plus our hit
    // mapping tables.
    size_t memory_bytes() const {
        return size_t(dev_.bytes()) + face_offset_.size() * sizeof(int64_t) +
               patches_.size() * sizeof(GridPatch);
    }

    // Whether map refines in double (the precision step trace_rays times apart).
    bool refines() const { return refine_; }

private:
    MeshView mesh_;
    DispProgram prog_;
    bool refine_;
    std::vector<int64_t> face_offset_;
    std::vector<GridPatch> patches_;
    int64_t num_grids_ = 0, num_vertices_ = 0;
    Device dev_;  // before scene_: destroyed after it
    Scene scene_;
};

}  // namespace dispbench::embree
