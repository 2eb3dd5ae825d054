// {"type": "sum", "terms": [...]} and {"type": "scale", "factor": s, "of": spec}.
#pragma once
#include <algorithm>

#include "program.hpp"

namespace dispbench {
double eval_node(const DispProgram& prog, int node, const EvalPoint& e);
Interval bound_node(const DispProgram& prog, int node, const TriCtx& tri);
}  // namespace dispbench

namespace dispbench::disp {

inline double sum_eval(const DispProgram& prog, int node, const EvalPoint& e) {
    double h = 0.0;
    for (int c = 0; c < prog.child_count[node]; ++c)
        h += eval_node(prog, prog.children[prog.child_off[node] + c], e);
    return h;
}
inline Interval sum_bound(const DispProgram& prog, int node, const TriCtx& tri) {
    Interval r{0.0, 0.0};
    for (int c = 0; c < prog.child_count[node]; ++c) {
        Interval b = bound_node(prog, prog.children[prog.child_off[node] + c], tri);
        r.lo += b.lo;
        r.hi += b.hi;
    }
    return r;
}

inline double scale_eval(const DispProgram& prog, int node, const EvalPoint& e) {
    return prog.par(node)[0] * eval_node(prog, prog.children[prog.child_off[node]], e);
}
inline Interval scale_bound(const DispProgram& prog, int node, const TriCtx& tri) {
    double s = prog.par(node)[0];
    Interval b = bound_node(prog, prog.children[prog.child_off[node]], tri);
    return {std::min(s * b.lo, s * b.hi), std::max(s * b.lo, s * b.hi)};
}

}  // namespace dispbench::disp
