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
};

}  // namespace dispbench::bind
