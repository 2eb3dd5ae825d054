// The kernel state of the tracers over direct's shell BVH (direct, march, cache): the
// ShellScene, built once (tracer_binding.hpp).
#pragma once
#include "dispbench/shell_scene.hpp"
#include "tracer_binding.hpp"

namespace dispbench::bind {

struct ShellKernel : Kernel {
    ShellScene sc;

    ShellKernel(const MeshView& mesh, const DispProgram& prog, bool walk = true) {
        sc.mesh = mesh;
        sc.prog = prog;
        sc.walk = walk;
        sc.build();
    }
    size_t memory_bytes() const { return sc.memory_bytes(); }
    // Method.update: the named faces' slabs, then the BVH over every face's shell box (the
    // build's, from the same boxes: a refit would order ties differently from a fresh build).
    // walkable depends on positions and normals alone.
    void update(const MeshView& mesh, const DispProgram& prog, const int32_t* faces, int64_t n,
                int) {
        sc.mesh = mesh;
        sc.prog = prog;
        for (int64_t i = 0; i < n; ++i) sc.slabs[size_t(faces[i])] = ShellSlabs::make(shell_tri(mesh, faces[i]));
        std::vector<Box> boxes(size_t(mesh.num_faces));
        for (int64_t f = 0; f < mesh.num_faces; ++f) boxes[size_t(f)] = shell_box(shell_tri(mesh, f));
        sc.bvh.build(boxes);
    }
};

}  // namespace dispbench::bind
