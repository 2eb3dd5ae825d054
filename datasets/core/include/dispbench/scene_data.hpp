// A scene's arrays, owned once (converted to double / int32 by the data floor's binding) and
// shared by every tracer built on the scene, and the per-tracer detail levels. The views the
// kernels read (MeshView) point into both: the mesh, uv, bounds and program into SceneData,
// N and edge_N into Levels, so one scene serves tracers at different levels without a copy.
#pragma once
#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "adjacency.hpp"
#include "displacement.hpp"
#include "mesh.hpp"

namespace dispbench {

struct Levels;

struct SceneData {
    std::vector<double> vertices, normals, uv, h_lo, h_hi;
    std::vector<int32_t> faces;
    std::vector<int32_t> uv_edge_face, uv_vertex_face;  // derived by finish(): see MeshView
    std::vector<int32_t> kind, param_off, child_off, child_count, children;
    std::vector<double> params;

    int64_t num_faces() const { return int64_t(faces.size() / 3); }

    // The mesh without levels (N and edge_N null): what the evaluators read.
    MeshView mesh() const {
        MeshView m;
        m.vertices = vertices.data();
        m.normals = normals.data();
        m.faces = faces.data();
        m.uv = uv.empty() ? nullptr : uv.data();
        m.h_lo = h_lo.empty() ? nullptr : h_lo.data();
        m.h_hi = h_hi.empty() ? nullptr : h_hi.data();
        m.uv_edge_face = uv_edge_face.empty() ? nullptr : uv_edge_face.data();
        m.uv_vertex_face = uv_vertex_face.empty() ? nullptr : uv_vertex_face.data();
        m.num_vertices = int64_t(vertices.size() / 3);
        m.num_faces = num_faces();
        return m;
    }
    // The mesh at a tracer's levels (defined below Levels).
    inline MeshView mesh(const Levels& levels) const;

    // Derives the uv seam rule's canonical faces once the arrays are in place (uv is (F,3,2),
    // one per face corner).
    void finish() {
        uv_edge_face.clear();
        uv_vertex_face.clear();
        if (uv.empty()) return;
        if (uv.size() != 2 * faces.size())
            throw std::invalid_argument("uv: expected (F, 3, 2) values, one per face corner");
        uv_edge_face = lowest_face_per_edge(mesh());
        uv_vertex_face.assign(vertices.size() / 3, -1);
        for (size_t q = 0; q < faces.size(); ++q)  // faces in order: the first is the lowest
            if (uv_vertex_face[size_t(faces[q])] < 0) uv_vertex_face[size_t(faces[q])] = int32_t(q / 3);
    }

    DispProgram program() const {
        DispProgram p;
        p.kind = kind.data();
        p.param_off = param_off.data();
        p.child_off = child_off.data();
        p.child_count = child_count.data();
        p.children = children.data();
        p.params = params.data();
        p.num_nodes = int32_t(kind.size());
        return p;
    }
    size_t memory_bytes() const {
        auto b = [](const auto& v) { return v.capacity() * sizeof(v[0]); };
        return b(vertices) + b(normals) + b(uv) + b(h_lo) + b(h_hi) + b(faces) + b(uv_edge_face) +
               b(uv_vertex_face) + b(kind) + b(param_off) + b(child_off) + b(child_count) +
               b(children) + b(params);
    }
};

// One tracer's detail level per face, and the conforming edge levels derived from them.
struct Levels {
    std::vector<int32_t> N;       // (F,)
    std::vector<int32_t> edge_N;  // (F,3): see MeshView::edge_N

    Levels() = default;
    Levels(const SceneData& s, std::vector<int32_t> levels) : N(std::move(levels)) {
        if (int64_t(N.size()) != s.num_faces())
            throw std::invalid_argument("levels: N needs one level per face");
        const std::vector<int32_t> adj = face_adjacency(s.mesh());
        edge_N.resize(adj.size());
        for (size_t e = 0; e < adj.size(); ++e) {
            const int32_t own = N[e / 3];
            edge_N[e] = adj[e] < 0 ? own : std::min(own, N[size_t(adj[e])]);
        }
    }
    size_t memory_bytes() const {
        return N.capacity() * sizeof(int32_t) + edge_N.capacity() * sizeof(int32_t);
    }
};

inline MeshView SceneData::mesh(const Levels& levels) const {
    MeshView m = mesh();
    m.N = levels.N.data();
    m.edge_N = levels.edge_N.data();
    return m;
}

}  // namespace dispbench
