// What `direct` and `march` share: the base mesh, per-face bounds and the top-level BVH over
// the faces' shell boxes. Nothing per micro-triangle is stored.
#pragma once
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

struct ShellScene {
    MeshView mesh;
    DispProgram prog;
    Bvh bvh;
    std::vector<uint8_t> walkable;  // (F,): columns_convex, so the walk alone is exact there
    bool walk = true;                // false: every face is searched exactly (direct's `walk`)

    void build() {
        walkable.assign(size_t(mesh.num_faces), 0);
        std::vector<Box> boxes(size_t(mesh.num_faces));
        for (int64_t f = 0; f < mesh.num_faces; ++f) {
            const ShellTri s = shell_tri(mesh, f);
            walkable[f] = walk && columns_convex(s);
            boxes[f] = shell_box(s);
        }
        bvh.build(boxes);
    }
    size_t memory_bytes() const { return bvh.memory_bytes() + walkable.capacity(); }
};

}  // namespace dispbench
