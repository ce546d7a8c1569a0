#!/usr/bin/env bash
# The demo: installs what it needs, builds from scratch, builds a small brittle tension bar,
# runs it through the MPI solver on 2 ranks and merges the per-rank results for ParaView.
#   ./scripts/demo.sh            (root, or a user with sudo, on Debian 12)
# Output: demo-output/ (model, results, merged/results.xdmf, merged/plots/*.png).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install-deps.sh build
build=${DLSM_BUILD_DIR:-build/demo}
rm -rf "$build"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DDLSM_BUILD_TESTS=OFF
cmake --build "$build" -j "$(nproc)"
out=demo-output
rm -rf "$out"
mkdir -p "$out"
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
echo "== 1. build a model: a brittle tension bar"
"$build/client/dlsm" model box --small --frames 10 -o "$out/bar"
echo "== 2. run it on 2 MPI ranks"
mpirun -np 2 --oversubscribe "$build/solver/dlsm-solve" "$out/bar" -o "$out/results" --threads 1
echo "== 3. merge the per-rank files"
"$build/client/dlsm" merge "$out/results"
echo
echo "Results: $out/results (per-rank frames, history.csv, run.json)"
echo "ParaView: open $(pwd)/$out/results/merged/results.xdmf"
echo "Plots:    $out/results/merged/plots/"
