// Non-owning view of a displaced base mesh: what every method's kernel reads.
#pragma once
#include <cstdint>

#include "vec.hpp"

namespace dispbench {

struct MeshView {
    const double* vertices = nullptr;  // (V,3)
    const double* normals = nullptr;   // (V,3), not necessarily unit
    const int32_t* faces = nullptr;    // (F,3), winding agrees with the normals
    const double* uv = nullptr;        // (V,2) or null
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
};

}  // namespace dispbench
