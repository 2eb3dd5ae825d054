// `hier`: the level-N micro-surface of `direct` (every point from grid_point, grid.hpp), traced
// through an implicit quadtree over each base triangle's barycentric grid.
//
// Tree. Face f at level N gets a virtual grid of side M = L 2^K >= N (K levels below the root,
// leaves L cells a side). The real grid is the corner of the virtual one at virtual corner 0:
// real point (i, j, k) is virtual (i + M - N, j, k). A node is a sub-triangle of the virtual
// grid, upright (points x >= a componentwise, side s) or inverted (points x <= c); its four
// children are the three corner sub-triangles and the inverted centre one. Nodes are stored in
// level order without pointers (children of node q at level l are 4q .. 4q + 3 at level l + 1);
// the root's box is per face (HierFace), also the face's box in the top-level BVH.
//
// Bounds (exact by construction). A leaf's box is the axis-aligned box of the displaced points
// S of its real grid points, as grid_point returns them: every micro-triangle of the leaf is
// the convex hull of three of them, so it lies in the box, whatever the normals' twist and
// including the points snapped to a coarser neighbour's edge (which are not convex
// combinations of the node's corners, so no prism-of-heights argument would cover them). A
// parent's box is the union of its children's. Leaf boxes are padded by 1e-9 of their
// magnitude and extent (far above the slab test's rounding). Stored boxes are 8-bit codes
// inside the parent's decoded box (6 bytes a node; the root's box is per face, in double):
// lower ends are encoded down and upper ends up, each checked in the very arithmetic the
// traversal decodes with (HierAxis), so the decoded box contains the padded exact one, and
// the ray's slab test runs in double on the decoded box. Leaf height ranges are 16-bit codes
// inside the face's range, encoded outward the same way. Virtual nodes with no real cell get
// an empty marker, which no ray enters.
//
// Traversal. Front to back over the top-level BVH of root boxes, then per face its root box and
// a fixed stack: a node's children are decoded and slab-tested, the ones entered are pushed
// far first, and a popped node whose entry t passed the best hit is dropped. A leaf of at most
// kHierScanLeaf cells a side is scanned cell by cell, a wider one descended on the fly (both
// cull cells by the leaf's height range before evaluating any height); a cell is tested with
// the watertight test of direct (intersect_triangle, ray.hpp) with corners in direct's order
// (so t, the barycentrics and the normal's orientation come out as direct's for the same
// cell). Since every micro-triangle lies in its leaf's box and every
// leaf's box in its ancestors', a nearer hit can only be pruned if its own box's entry is past
// the best t: the first hit is exact, not a heuristic.
//
// The code is split by role: hier_layout.hpp (records and index arithmetic), hier_codec.hpp
// (box and range codes, slab tests), hier_build.hpp (plan and build), hier_leaf.hpp and
// hier_traverse.hpp (the per-ray walk). Include this header.
#pragma once
#include "hier_layout.hpp"
#include "hier_codec.hpp"
#include "hier_build.hpp"
#include "hier_leaf.hpp"
#include "hier_traverse.hpp"
