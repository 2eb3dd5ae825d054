// {"type": "constant", "value": c}: h = c everywhere; the displaced surface is exactly the
// flat offset triangle (p_i + c n_i) at every N, an oracle for any mesh. Its bound is exact.
#pragma once
#include "interval.hpp"
#include "program.hpp"

namespace dispbench::disp {

inline double constant_eval(const DispProgram& prog, int node, const EvalPoint&) {
    return prog.par(node)[0];
}
inline Iv constant_box(const DispProgram& prog, int node, const TriCtx&, const SubTri&) {
    return iv(prog.par(node)[0]);
}

}  // namespace dispbench::disp
