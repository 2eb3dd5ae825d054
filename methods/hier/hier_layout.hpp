// hier's tree layout (hier.hpp has the whole design): the per-face records and the node,
// range and leaf-count arithmetic, the sub-triangles of the virtual grid, and the slots
// of a face's stored grid (hierstore). What build and traversal agree on, with no code of
// either.
#pragma once
#include <cstdint>

#include "dispbench/grid.hpp"
#include "dispbench/hit.hpp"
#include "dispbench/mesh.hpp"

namespace dispbench {

// Largest leaf side the fixed per-ray row buffers hold.
constexpr int kHierMaxLeaf = 64;
// Leaves up to this side are scanned cell by cell; wider ones are descended on the fly.
constexpr int kHierScanLeaf = 4;

// The normal is the micro-triangle's unit geometric normal.
struct HierHit : SurfaceHit {
    int32_t cells = 0, nodes = 0, faces = 0;
    int32_t subs = 0;    // on-the-fly sub-triangle tests inside leaves
    int32_t leaves = 0;  // leaves entered
};

struct HierStats {
    int64_t overruns = 0;  // stack overflows (impossible by construction: depth <= 3K + 4)
};

// The boxes of four siblings (the children of one node), 8 bits a coordinate inside their
// parent's decoded box (HierAxis): 6 bytes a node instead of 24, so the default budget holds
// one level more. Lower ends are encoded down and upper ends up, each checked in the very
// arithmetic the traversal decodes with, so a decoded box always contains the node's exact
// (padded) box. Stored by axis, then child (lo[a][c]): one 4-byte load gives an axis of all
// four children to the vector test (children_slab). lo[0][c] > hi[0][c] marks a child with no
// real cell (a virtual one), which no ray enters.
struct HierQuad {
    uint8_t lo[3][4], hi[3][4];
};

// A leaf's grid heights, 16 bits each inside the face's range [HierFace::hlo, hhi] (8 would
// leave a deep leaf's range many times its true width), encoded outward as node boxes are:
// with the normals they bound where each of its (unsnapped) displaced points can be, which
// culls cells before any height is evaluated.
constexpr int kHierRangeSteps = 65535;
struct HierRange {
    uint16_t lo, hi;
};

struct HierFace {
    int64_t first = 0;  // index of this face's level-1 nodes in HierScene::nodes
    int64_t rfirst = 0; // index of this face's leaves in HierScene::ranges (K >= 1)
    double blo[3] = {0, 0, 0}, bhi[3] = {0, 0, 0};  // the root's box (padded, exact), the
                                                    // frame of the level-1 codes
    double hlo = 0, hhi = 0;  // the face's grid heights' range, the frame of the leaf codes
    int32_t K = 0;      // levels below the root
    int32_t L = 1;      // leaf side in cells
    int32_t M = 1;      // virtual grid side, L 2^K
};

// Number of stored nodes (levels 1 .. K) of a tree of depth K.
inline int64_t hier_node_count(int K) { return 4 * ((int64_t(1) << (2 * K)) - 1) / 3; }
// First index of level l (>= 1) inside a face's nodes.
inline int64_t hier_level_first(int l) { return hier_node_count(l - 1); }
// Bytes of a face's tree of depth K: node boxes and leaf ranges.
inline int64_t hier_node_bytes(int K) {
    return K == 0 ? 0
                  : hier_node_count(K) / 4 * int64_t(sizeof(HierQuad)) +
                        (int64_t(1) << (2 * K)) * int64_t(sizeof(HierRange));
}

namespace detail {

// A sub-triangle of the virtual grid: upright with base corner v (its points x >= v, x summing
// to M) or inverted with apex bound v (its points x <= v); side s.
struct HierTri {
    int v[3];
    int s;
    bool up;
};

inline HierTri hier_child(const HierTri& t, int c) {
    HierTri ch;
    const int h = t.s / 2;
    ch.s = h;
    if (c < 3) {
        // The corner child at corner c keeps the parent's orientation.
        ch.up = t.up;
        for (int q = 0; q < 3; ++q) ch.v[q] = t.v[q] + (q == c ? (t.up ? h : -h) : 0);
    } else {
        ch.up = !t.up;
        for (int q = 0; q < 3; ++q) ch.v[q] = t.v[q] + (t.up ? h : -h);
    }
    return ch;
}

// Visits the grid points of a sub-triangle of face f row by row (local v, then u) with their
// local coordinates; point(x0, x1, x2) is virtual, real iff x0 >= M - N.
template <class F>
void hier_rows(const HierTri& t, int M, F&& visit) {
    (void)M;
    const int sg = t.up ? 1 : -1;
    for (int v = 0; v <= t.s; ++v)
        for (int u = 0; u + v <= t.s; ++u) {
            const int x1 = t.v[1] + sg * u, x2 = t.v[2] + sg * v;
            visit(u, v, M - x1 - x2, x1, x2);
        }
}

inline GridPoint hier_grid_point(const FaceGrid& fg, int M, int x0, int x1, int x2) {
    return fg.point(x0 - (M - fg.N), x1, x2);
}

// Slots of a face's stored grid (hierstore): every point (i, j, k) by rows of k (grid.hpp's
// point_index with k as the row), and the 3N boundary points (some coordinate 0) apart: the
// k = 0 row, then j = 0, then i = 0.
inline int64_t hier_point_index(int N, int j, int k) { return point_index(N, k, j); }
inline int64_t hier_edge_index(int N, int j, int k) {
    return k == 0 ? j : (j == 0 ? N + k : 2 * N + k);
}

// A face's grid as the leaves read it: its constants, and with stored heights (hierstore) the
// face's slice of them. Null h: every point is evaluated (hier).
struct LeafGrid {
    FaceGrid fg;
    const double* h;  // interior points' heights by hier_point_index
    const V3* edge;   // boundary points' displaced positions by hier_edge_index
};

}  // namespace detail

}  // namespace dispbench
