// Owned copies of a scene's arrays (converted once to double / int32 by the bindings), and the
// views the kernels read. memory_bytes() is what a method holds for the base mesh.
#pragma once
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "adjacency.hpp"
#include "displacement.hpp"
#include "mesh.hpp"

namespace dispbench {

struct SceneData {
    std::vector<double> vertices, normals, uv, h_lo, h_hi;
    std::vector<int32_t> faces, N;
    std::vector<int32_t> edge_N;  // derived by finish(): see MeshView::edge_N
    std::vector<int32_t> uv_edge_face, uv_vertex_face;  // derived by finish(): see MeshView
    std::vector<int32_t> kind, param_off, child_off, child_count, children;
    std::vector<double> params;

    MeshView mesh() const {
        MeshView m;
        m.vertices = vertices.data();
        m.normals = normals.data();
        m.faces = faces.data();
        m.uv = uv.empty() ? nullptr : uv.data();
        m.h_lo = h_lo.empty() ? nullptr : h_lo.data();
        m.h_hi = h_hi.empty() ? nullptr : h_hi.data();
        m.N = N.empty() ? nullptr : N.data();
        m.edge_N = edge_N.empty() ? nullptr : edge_N.data();
        m.uv_edge_face = uv_edge_face.empty() ? nullptr : uv_edge_face.data();
        m.uv_vertex_face = uv_vertex_face.empty() ? nullptr : uv_vertex_face.data();
        m.num_vertices = int64_t(vertices.size() / 3);
        m.num_faces = int64_t(faces.size() / 3);
        return m;
    }
    // Derives the conforming edge levels once the arrays are in place, and the uv seam rule's canonical faces (uv is (F,3,2), one per face corner).
    void finish() {
        edge_N.clear();
        uv_edge_face.clear();
        uv_vertex_face.clear();
        if (!uv.empty()) {
            if (uv.size() != 2 * faces.size())
                throw std::invalid_argument("uv: expected (F, 3, 2) values, one per face corner");
            uv_edge_face = lowest_face_per_edge(mesh());
            uv_vertex_face.assign(vertices.size() / 3, -1);
            for (size_t q = 0; q < faces.size(); ++q)  // faces in order: the first is the lowest
                if (uv_vertex_face[size_t(faces[q])] < 0) uv_vertex_face[size_t(faces[q])] = int32_t(q / 3);
        }
        if (N.empty()) return;
        MeshView m = mesh();
        std::vector<int32_t> adj = face_adjacency(m);
        edge_N.resize(adj.size());
        for (size_t e = 0; e < adj.size(); ++e) {
            int32_t own = N[e / 3];
            edge_N[e] = adj[e] < 0 ? own : std::min(own, N[size_t(adj[e])]);
        }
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
        return b(vertices) + b(normals) + b(uv) + b(h_lo) + b(h_hi) + b(faces) + b(N) + b(edge_N) + b(uv_edge_face) + b(uv_vertex_face) + b(kind) +
               b(param_off) + b(child_off) + b(child_count) + b(children) + b(params);
    }
};

}  // namespace dispbench
