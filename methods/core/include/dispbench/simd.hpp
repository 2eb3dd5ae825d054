// Compiler attributes the per-ray kernels share: forced inlining (so that the vector code of a
// step runs in the registers of its caller's clone) and target clones (each hot loop compiled
// for AVX2 and for baseline x86-64; the loader picks). Both clones run the same IEEE
// operations (no FMA: AVX2 does not imply it, and the build uses -ffp-contract=off), so the
// same numbers come out on every machine.
#pragma once

#if defined(__GNUC__)
#define DISPBENCH_INLINE inline __attribute__((always_inline))
#define DISPBENCH_LAMBDA_INLINE __attribute__((always_inline))  // a lambda takes no `inline`
#else
#define DISPBENCH_INLINE inline
#define DISPBENCH_LAMBDA_INLINE
#endif
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define DISPBENCH_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define DISPBENCH_CLONES
#endif

namespace dispbench {

// clip_slab (bvh.hpp) lane by lane, for any GCC vector type of doubles: the swap as a
// select, then the same inside-out comparisons, so a NaN crossing (a slab parallel to the
// ray) leaves its lane's interval as it is.
template <class V>
DISPBENCH_INLINE void clip_slab_lanes(V ta, V tb, V& t0, V& t1) {
    const auto sw = ta > tb;
    const V tn = sw ? tb : ta, tf = sw ? ta : tb;
    t0 = tn > t0 ? tn : t0;
    t1 = tf < t1 ? tf : t1;
}

}  // namespace dispbench
