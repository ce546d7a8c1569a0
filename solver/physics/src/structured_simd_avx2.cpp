// The structured vector kernels for AVX2: 4 lanes (structured_simd.inc); CMake
// compiles this file with that set's flags and structured.cpp calls it only on a CPU that
// has the set.
#define DLSM_SC_LANES 4
#define DLSM_SC_ENTRY simd_avx2
#define DLSM_SC_NAME "avx2"
#include "structured_simd.inc"
