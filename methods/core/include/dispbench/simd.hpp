// Compiler attributes the per-ray kernels share: forced inlining (so that the vector code of a
// step runs in the registers of its caller's clone) and target clones (each hot loop compiled
// for AVX2 and for baseline x86-64; the loader picks). Both clones run the same IEEE
// operations (no FMA: AVX2 does not imply it, and the build uses -ffp-contract=off), so the
// same numbers come out on every machine.
#pragma once

#if defined(__GNUC__)
#define DISPBENCH_INLINE inline __attribute__((always_inline))
#else
#define DISPBENCH_INLINE inline
#endif
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define DISPBENCH_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define DISPBENCH_CLONES
#endif
