// Face adjacency of a triangle mesh: the face across each edge, for walks that must look
// across base edges (a micro-triangle can stick out of its own shell by a sliver).
#pragma once
#include <algorithm>
#include <cstdint>
#include <tuple>
#include <vector>

#include "mesh.hpp"

namespace dispbench {

namespace detail {

// Calls group(first, last) for each edge of the mesh with the half-edges (3 f + m, the edge
// opposite corner m of face f) that share it, in increasing order of 3 f + m.
template <class Group>
void for_each_edge(const MeshView& m, Group&& group) {
    const int64_t F = m.num_faces;
    std::vector<std::tuple<int32_t, int32_t, int64_t>> edges;  // (lo vertex, hi vertex, 3f+m)
    edges.reserve(size_t(3 * F));
    for (int64_t f = 0; f < F; ++f)
        for (int c = 0; c < 3; ++c) {
            int32_t a = m.corner(f, (c + 1) % 3), b = m.corner(f, (c + 2) % 3);
            edges.emplace_back(std::min(a, b), std::max(a, b), 3 * f + c);
        }
    std::sort(edges.begin(), edges.end());
    std::vector<int64_t> ids;
    for (size_t i = 0; i < edges.size();) {
        size_t j = i;
        while (j < edges.size() && std::get<0>(edges[j]) == std::get<0>(edges[i]) &&
               std::get<1>(edges[j]) == std::get<1>(edges[i]))
            ++j;
        ids.clear();
        for (size_t q = i; q < j; ++q) ids.push_back(std::get<2>(edges[q]));
        group(ids.data(), ids.data() + ids.size());
        i = j;
    }
}

}  // namespace detail

// adj[3 f + m] is the face across the edge opposite corner m of face f, or -1 on a border
// (or on a non-manifold edge, where "the" neighbour is not defined).
inline std::vector<int32_t> face_adjacency(const MeshView& m) {
    std::vector<int32_t> adj(size_t(3 * m.num_faces), -1);
    detail::for_each_edge(m, [&](const int64_t* e, const int64_t* end) {
        if (end - e != 2) return;
        adj[size_t(e[0])] = int32_t(e[1] / 3);
        adj[size_t(e[1])] = int32_t(e[0] / 3);
    });
    return adj;
}

// low[3 f + m] is the lowest-index face sharing the edge opposite corner m of face f (f itself
// on a border; the lowest of all on a non-manifold edge): the face whose uv the edge's grid
// points take, so that all faces of the edge agree across a uv seam (grid.hpp).
inline std::vector<int32_t> lowest_face_per_edge(const MeshView& m) {
    std::vector<int32_t> low(size_t(3 * m.num_faces));
    detail::for_each_edge(m, [&](const int64_t* e, const int64_t* end) {
        const int32_t lowest = int32_t(e[0] / 3);  // sorted: the first is the lowest
        for (const int64_t* q = e; q != end; ++q) low[size_t(*q)] = lowest;
    });
    return low;
}

}  // namespace dispbench
