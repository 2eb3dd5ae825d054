// What `direct` and `march` share: the base mesh, per-face bounds and the top-level BVH over
// the faces' shell boxes. Nothing per micro-triangle is stored.
#pragma once
#include <algorithm>
#include <cmath>
#include <vector>

#include "bvh.hpp"
#include "dispbench/displacement.hpp"
#include "dispbench/mesh.hpp"
#include "shell.hpp"

namespace dispbench {

inline ShellTri shell_tri(const MeshView& m, int64_t f) {
    ShellTri s;
    for (int c = 0; c < 3; ++c) {
        int32_t v = m.corner(f, c);
        s.p[c] = m.p(v);
        s.n[c] = m.n(v);
    }
    s.h_lo = m.h_lo[f];
    s.h_hi = m.h_hi[f];
    return s;
}

// The box of the six shell corners p_i + h n_i, h in {h_lo, h_hi}: every shell point, and so
// every micro-triangle, is a convex combination of them.
inline Box shell_box(const ShellTri& s) {
    Box b;
    for (int c = 0; c < 3; ++c) {
        b.grow(s.p[c] + s.h_lo * s.n[c]);
        b.grow(s.p[c] + s.h_hi * s.n[c]);
    }
    return b;
}

// Whether the walk alone is exact on a face: its rulings p_i + s n_i are all parallel, or all
// pass through one point at one common parameter s (radial normals of a sphere). Then every
// cell's column is convex with flat caps and planar walls, and the flat micro-triangle through
// three points on its edges lies inside it (its shell height is the weighted mean of the
// corners', so the face's bounds hold it too). Rounding-level deviations count as such.
inline bool columns_convex(const ShellTri& s) {
    const double tol = 1e-9;
    bool parallel = true;
    for (int a = 0; a < 3; ++a) {
        const V3 na = s.n[a], nb = s.n[(a + 1) % 3];
        const V3 x = cross(na, nb);
        parallel &= dot(na, nb) > 0 && dot(x, x) <= tol * tol * dot(na, na) * dot(nb, nb);
    }
    if (parallel) return true;
    // p_0 - p_i = -s (n_0 - n_i) for i = 1, 2 with one s (least squares, then the residual).
    const V3 D1 = s.p[0] - s.p[1], D2 = s.p[0] - s.p[2];
    const V3 E1 = s.n[0] - s.n[1], E2 = s.n[0] - s.n[2];
    const double ee = dot(E1, E1) + dot(E2, E2);
    if (ee == 0) return false;
    const double t = -(dot(D1, E1) + dot(D2, E2)) / ee;
    const V3 r1 = D1 + t * E1, r2 = D2 + t * E2;
    return dot(r1, r1) + dot(r2, r2) <= tol * tol * (dot(D1, D1) + dot(D2, D2));
}

// Four slabs that hold a face's shell: along the base triangle's normal m and along the three
// in-plane edge normals m x (p_b - p_a), each from the lowest to the highest of the six shell
// corners (their convex hull holds the shell and every micro-triangle), padded by 1e-9 of the
// corners' coordinate scale, millions of ulps above the rounding of the test. A ray that meets
// none of its face's micro-triangles in [t_min, t_best] is usually outside one of them: much
// cheaper to find out than the shell's five surfaces (line_shell), and most faces whose box a
// ray meets are missed. (cache.hpp tests the same slabs before tessellating a face.)
struct ShellSlabs {
    V3 u[4];
    double lo[4], hi[4];
    double pad[4];  // per unit of |o|_1: the padding for the rounding of u . o

    static ShellSlabs make(const ShellTri& s) {
        ShellSlabs fs;
        const V3 m = cross(s.p[1] - s.p[0], s.p[2] - s.p[0]);
        fs.u[0] = m;
        for (int q = 0; q < 3; ++q) fs.u[q + 1] = cross(m, s.p[(q + 2) % 3] - s.p[(q + 1) % 3]);
        V3 c[6];
        double scale = 0;
        for (int q = 0; q < 3; ++q) {
            c[2 * q] = s.p[q] + s.h_lo * s.n[q];
            c[2 * q + 1] = s.p[q] + s.h_hi * s.n[q];
            for (int k = 0; k < 2; ++k)
                scale = std::max(scale, std::fabs(c[2 * q + k].x) + std::fabs(c[2 * q + k].y) +
                                            std::fabs(c[2 * q + k].z));
        }
        for (int k = 0; k < 4; ++k) {
            double lo = INFINITY, hi = -INFINITY;
            for (const V3& x : c) lo = std::min(lo, dot(fs.u[k], x)), hi = std::max(hi, dot(fs.u[k], x));
            const double u1 = std::fabs(fs.u[k].x) + std::fabs(fs.u[k].y) + std::fabs(fs.u[k].z);
            const double padding = 1e-9 * u1 * scale;
            fs.lo[k] = lo - padding;
            fs.hi[k] = hi + padding;
            fs.pad[k] = 1e-9 * u1;
        }
        return fs;
    }

    // False only if the ray misses the slabs' intersection for t in [t_min, t_best].
    bool may_meet(const Ray& r, double o1, double tbest) const {
        double t0 = r.tmin, t1 = tbest;
        for (int k = 0; k < 4; ++k) {
            const double pk = pad[k] * o1;
            const double a = dot(u[k], r.o), b = dot(u[k], r.d);
            const double lo_k = lo[k] - pk - a, hi_k = hi[k] + pk - a;  // bounds on t b
            if (b == 0) {
                if (lo_k > 0 || hi_k < 0) return false;
                continue;
            }
            const double inv = 1.0 / b;
            // t0, t1 are never NaN (clip_slab does not take a NaN crossing), so its
            // !(t0 <= t1) is this test's old t0 > t1.
            if (!clip_slab(lo_k * inv, hi_k * inv, t0, t1)) return false;
        }
        return true;
    }
};

struct ShellScene {
    MeshView mesh;
    DispProgram prog;
    Bvh bvh;
    std::vector<uint8_t> walkable;  // (F,): columns_convex, so the walk alone is exact there
    std::vector<ShellSlabs> slabs;   // (F,): a cheap first test of each face's shell
    bool walk = true;                // false: every face is searched exactly (direct's `walk`)

    void build() {
        walkable.assign(size_t(mesh.num_faces), 0);
        std::vector<Box> boxes(size_t(mesh.num_faces));
        slabs.resize(size_t(mesh.num_faces));
        for (int64_t f = 0; f < mesh.num_faces; ++f) {
            const ShellTri s = shell_tri(mesh, f);
            slabs[f] = ShellSlabs::make(s);
            walkable[f] = walk && columns_convex(s);
            boxes[f] = shell_box(s);
        }
        bvh.build(boxes);
    }
    size_t memory_bytes() const {
        return bvh.memory_bytes() + walkable.capacity() + slabs.capacity() * sizeof(ShellSlabs);
    }
};

}  // namespace dispbench
