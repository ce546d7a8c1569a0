// The structured vector kernels for AVX-512: 8 lanes (structured_simd.inc); CMake
// compiles this file with that set's flags and structured.cpp calls it only on a CPU that
// has the set.
#define DLSM_SC_LANES 8
#define DLSM_SC_ENTRY simd_avx512
#define DLSM_SC_NAME "avx512"
#include "structured_simd.inc"
