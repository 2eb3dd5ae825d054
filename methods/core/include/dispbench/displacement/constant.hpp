// {"type": "constant", "value": c}: h = c everywhere; the displaced surface is exactly the
// flat offset triangle (p_i + c n_i) at every N, an oracle for any mesh.
#pragma once
#include "program.hpp"

namespace dispbench::disp {

inline double constant_eval(const DispProgram& prog, int node, const EvalPoint&) {
    return prog.par(node)[0];
}
inline Interval constant_bound(const DispProgram& prog, int node, const TriCtx&) {
    double c = prog.par(node)[0];
    return {c, c};
}

}  // namespace dispbench::disp
