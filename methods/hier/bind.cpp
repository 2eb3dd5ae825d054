// dispbench.methods.hier._hier: the hierarchical traversal (hier.hpp) bound through the one
// tracer binding (tracer_binding.hpp); every height is evaluated where a leaf needs it.
#include "hier_kernel.hpp"

using namespace dispbench;

namespace {

struct Hier : bind::HierKernel {
    Hier(const MeshView& m, const DispProgram& p, const bind::Cancel& cancel, int leaf,
         double max_bytes_per_tri, int threads)
        : HierKernel(m, p, cancel, leaf, max_bytes_per_tri, threads, false) {}
};

}  // namespace

NB_MODULE(_hier, m) {
    m.doc() = "Hierarchical traversal of the level-N micro-surface: a quadtree over each face.";
    bind::hier_tracer<Hier>(m, "HierTracer", "The quadtree traversal of a SceneData at levels N.", false);
}
