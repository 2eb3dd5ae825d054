// What `direct` and `march` share: the base mesh, per-face bounds and the top-level BVH over
// the faces' shell boxes. Nothing per micro-triangle is stored.
#pragma once
#include <vector>

#include "adjacency.hpp"
#include "bvh.hpp"
#include "displacement.hpp"
#include "mesh.hpp"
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

struct ShellScene {
    MeshView mesh;
    DispProgram prog;
    Bvh bvh;
    std::vector<int32_t> adjacency;  // (F,3): face across the edge opposite each corner
    std::vector<uint8_t> twisted;    // (F,3): that edge's side wall is not planar

    void build() {
        adjacency = face_adjacency(mesh);
        // A side wall is planar when the edge and its two normals are coplanar (always so for
        // radial normals); only a twisted wall lets a micro-triangle poke into the neighbour.
        twisted.assign(size_t(3 * mesh.num_faces), 0);
        for (int64_t f = 0; f < mesh.num_faces; ++f)
            for (int c = 0; c < 3; ++c) {
                int32_t a = mesh.corner(f, (c + 1) % 3), b = mesh.corner(f, (c + 2) % 3);
                V3 e = mesh.p(b) - mesh.p(a), na = mesh.n(a), nb = mesh.n(b);
                double vol = dot(e, cross(na, nb));
                twisted[3 * f + c] = std::fabs(vol) > 1e-9 * length(e) * length(na) * length(nb);
            }
        std::vector<Box> boxes(size_t(mesh.num_faces));
        for (int64_t f = 0; f < mesh.num_faces; ++f) boxes[f] = shell_box(shell_tri(mesh, f));
        bvh.build(boxes);
    }
    size_t memory_bytes() const {
        return bvh.memory_bytes() + adjacency.capacity() * sizeof(int32_t) + twisted.capacity();
    }
};

}  // namespace dispbench
