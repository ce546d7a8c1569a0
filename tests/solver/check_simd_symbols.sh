#!/bin/sh
# The instruction-set translation units of the structured kernels (structured_simd_avx2.cpp,
# structured_simd_avx512.cpp) are compiled with flags the rest of the solver is not: a function
# they define with external or vague linkage (an inline function or template instantiation from
# a shared header, merged by the linker with the other translation units' copies) could carry
# AVX2/AVX-512 instructions into code that runs on any CPU. Each must define exactly one global
# symbol, its entry point, and nothing weak.
#   check_simd_symbols.sh LIBDLSM_PHYSICS.a
set -eu
lib=$1
status=0
for isa in avx2 avx512; do
  syms=$(nm -C --defined-only "$lib" | awk -v m="structured_simd_$isa.cpp.o:" '
    $0 == m { f = 1; next }
    /^$/ { f = 0 }
    f && $2 !~ /^[tdbr]$/ { $1 = ""; print }')
  expected=" T dlsm::physics::sc::simd_$isa()"
  if [ "$syms" != "$expected" ]; then
    echo "structured_simd_$isa.cpp.o defines more than its entry point:"
    echo "$syms"
    status=1
  else
    echo "structured_simd_$isa.cpp.o: only$expected"
  fi
done
exit $status
