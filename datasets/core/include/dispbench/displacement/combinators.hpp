// {"type": "sum", "terms": [...]} and {"type": "scale", "factor": s, "of": spec}.
// Their enclosures over a sub-triangle are interval sums and products of the children's:
// loose on a whole face, where the terms' extremes fall at different places, but tight on the
// small pieces the face's branch and bound refines to (interval.hpp).
#pragma once
#include <algorithm>

#include "interval.hpp"
#include "program.hpp"

namespace dispbench {
double eval_node(const DispProgram& prog, int node, const EvalPoint& e);
disp::Iv box_node(const DispProgram& prog, int node, const TriCtx& tri, const disp::SubTri& s);
}  // namespace dispbench

namespace dispbench::disp {

inline double sum_eval(const DispProgram& prog, int node, const EvalPoint& e) {
    double h = 0.0;
    for (int c = 0; c < prog.child_count[node]; ++c)
        h += eval_node(prog, prog.children[prog.child_off[node] + c], e);
    return h;
}
inline Iv sum_box(const DispProgram& prog, int node, const TriCtx& tri, const SubTri& s) {
    Iv r = iv(0.0);
    for (int c = 0; c < prog.child_count[node]; ++c)
        r = r + box_node(prog, prog.children[prog.child_off[node] + c], tri, s);
    return r;
}

inline double scale_eval(const DispProgram& prog, int node, const EvalPoint& e) {
    return prog.par(node)[0] * eval_node(prog, prog.children[prog.child_off[node]], e);
}
inline Iv scale_box(const DispProgram& prog, int node, const TriCtx& tri, const SubTri& s) {
    return iv(prog.par(node)[0]) * box_node(prog, prog.children[prog.child_off[node]], tri, s);
}

}  // namespace dispbench::disp
