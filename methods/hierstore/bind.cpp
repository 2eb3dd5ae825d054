// dispbench.methods.hierstore._hierstore: hier's traversal (hier.hpp) over the level-N grid
// heights kept from the build, bound through the one tracer binding (tracer_binding.hpp).
#include "../hier/hier_kernel.hpp"

using namespace dispbench;

namespace {

struct HierStore : bind::HierKernel {
    HierStore(const MeshView& m, const DispProgram& p, const bind::Cancel& cancel, int leaf,
              double max_bytes_per_tri, int threads)
        : HierKernel(m, p, cancel, leaf, max_bytes_per_tri, threads, true) {}
};

}  // namespace

NB_MODULE(_hierstore, m) {
    m.doc() = "hier's quadtree traversal reading the level-N heights stored at build.";
    bind::hier_tracer<HierStore>(m, "HierStoreTracer",
                                 "The quadtree traversal of a SceneData at levels N, heights "
                                 "stored.",
                                 true);
}
