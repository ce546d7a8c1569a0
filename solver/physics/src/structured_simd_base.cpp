// The structured vector kernels for the compiler's default instruction set (SSE2 on x86-64,
// NEON on AArch64): 2 lanes (structured_simd.inc). Compiled with the project's flags only, so
// it runs wherever the rest of the solver does.
#define DLSM_SC_LANES 2
#define DLSM_SC_ENTRY simd_base
#define DLSM_SC_NAME "base"
#include "structured_simd.inc"
