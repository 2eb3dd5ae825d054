// Non-owning view of a displaced base mesh: what every method's kernel reads.
#pragma once
#include <cstdint>

#include "vec.hpp"

namespace dispbench {

struct MeshView {
    const double* vertices = nullptr;  // (V,3)
    const double* normals = nullptr;   // (V,3), not necessarily unit
    const int32_t* faces = nullptr;    // (F,3), winding agrees with the normals
    const double* uv = nullptr;        // (F,3,2) uv per face corner, or null
    // Across a uv seam the two faces of an edge hold different uvs for its vertices; grid
    // points on an edge take the uv of the edge's lowest-index face, and base vertices that of
    // the vertex's lowest-index face, so every face computes the same h there (grid.hpp).
    const int32_t* uv_edge_face = nullptr;    // (F,3) per edge opposite each corner
    const int32_t* uv_vertex_face = nullptr;  // (V,)
    const double* h_lo = nullptr;      // (F,) lower displacement bound per face
    const double* h_hi = nullptr;      // (F,) upper displacement bound per face
    const int32_t* N = nullptr;        // (F,) detail level per face
    const int32_t* edge_N = nullptr;   // (F,3) level of the edge opposite each corner: the
                                       // lower of the two faces' levels (conforming edges)
    int64_t num_vertices = 0;
    int64_t num_faces = 0;

    V3 p(int32_t v) const { return load3(vertices + 3 * int64_t(v)); }
    V3 n(int32_t v) const { return load3(normals + 3 * int64_t(v)); }
    int32_t corner(int64_t f, int c) const { return faces[3 * f + c]; }
    // The uv that face g holds for its corner at mesh vertex v (v must be a corner of g).
    const double* corner_uv(int64_t g, int32_t v) const {
        const int c = faces[3 * g] == v ? 0 : (faces[3 * g + 1] == v ? 1 : 2);
        return uv + 6 * g + 2 * c;
    }
};

}  // namespace dispbench
