#!/usr/bin/env bash
# Runs clang-tidy (Debian's clang-tidy 14, checks in .clang-tidy) over the project's own C++
# sources — the libraries, executables and tests — with the compile commands of a configured
# build folder; any warning fails. CI runs it after the build (scripts/test.sh).
#   scripts/check-tidy.sh [BUILD_DIR] [FILE...]     (BUILD_DIR default build/default)
# Not checked: the vector kernels' translation units (solver/physics/src/structured_simd_*.cpp:
# GCC's __builtin_shuffle, which clang does not have; their scalar twin structured.cpp is
# checked) and the libFuzzer targets (clang-only build, tests/fuzz).
set -euo pipefail
cd "$(dirname "$0")/.."
build=${1:-build/default}
shift || true
if [[ ! -f $build/compile_commands.json ]]; then
  echo "check-tidy: $build/compile_commands.json missing: configure the build first" >&2
  exit 2
fi
if (($# > 0)); then
  files=("$@")
else
  mapfile -t files < <(git ls-files 'common/*.cpp' 'server/*.cpp' 'client/*.cpp' 'solver/*.cpp' \
      'tests/*.cpp' 'bench/*.cpp' | grep -v -e '^tests/fuzz/' -e 'structured_simd_')
fi
jobs=${DLSM_JOBS:-$(nproc)}
log=$(mktemp)
trap 'rm -f "$log"' EXIT
if ! run-clang-tidy-14 -quiet -j "$jobs" -p "$build" "${files[@]}" >"$log" 2>&1 ||
    grep -q -e 'warning:' -e 'error:' "$log"; then
  grep -A3 -e 'warning:' -e 'error:' "$log" >&2 || cat "$log" >&2
  echo "check-tidy: clang-tidy found problems (see above; .clang-tidy lists the checks)" >&2
  exit 1
fi
echo "check-tidy: ${#files[@]} files clean"
