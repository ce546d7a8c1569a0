#!/usr/bin/env bash
# The whole test suite from scratch: installs what it needs, configures and builds in a fresh
# build folder, then runs every test through ctest (unit, MPI at 1/2/4 ranks, integration).
#   ./scripts/test.sh            (root, or a user with sudo, on Debian 12)
# Environment: DLSM_BUILD_DIR (default build/test), DLSM_JOBS (default: nproc).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install-deps.sh test
build=${DLSM_BUILD_DIR:-build/test}
jobs=${DLSM_JOBS:-$(nproc)}
rm -rf "$build"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo
cmake --build "$build" -j "$jobs"
cd "$build"
ctest --output-on-failure -j "$jobs" --timeout 900
