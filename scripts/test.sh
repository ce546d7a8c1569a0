#!/usr/bin/env bash
# The whole test suite from scratch: installs what it needs, configures and builds in a fresh
# build folder, then runs every test through ctest (unit, MPI at 1/2/4 ranks, integration).
# Before building: the formatting check (scripts/check-format.sh); after the build, clang-tidy
# (scripts/check-tidy.sh).
#   ./scripts/test.sh            (root, or a user with sudo, on Debian 12)
# Environment: DLSM_BUILD_DIR (default build/test), DLSM_JOBS (default: nproc),
# DLSM_FUZZ_SECONDS (seconds per fuzz target, default 20; 0 skips fuzzing).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install-deps.sh test
./scripts/check-format.sh
build=${DLSM_BUILD_DIR:-build/test}
jobs=${DLSM_JOBS:-$(nproc)}
rm -rf "$build"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo
cmake --build "$build" -j "$jobs"
# clang-tidy over the project's own sources (.clang-tidy; zero warnings), from the build's
# compile commands.
DLSM_JOBS=$jobs ./scripts/check-tidy.sh "$build"
# The fuzz targets (clang, ASan + UBSan; docs/FUZZING.md): a short run each, from their seeds and
# regression inputs; any finding fails. DLSM_FUZZ_SECONDS=0 skips them.
fuzz_seconds=${DLSM_FUZZ_SECONDS:-20}
if ((fuzz_seconds > 0)); then
  ./scripts/fuzz.sh --jobs "$jobs" --regress
  # Not particles_h5: fuzzing it finds defects of libhdf5 1.10.8 itself within seconds (docs/
  # FUZZING.md, "libhdf5"), which the daemon contains in its validator process; its seeds and
  # regressions are replayed above, and longer runs are made by hand.
  ./scripts/fuzz.sh --no-build --seconds "$fuzz_seconds" protocol header manifest config_json model_json
fi
# Last, so that its summary closes the output.
cd "$build"
ctest --output-on-failure -j "$jobs" --timeout 900
