#!/usr/bin/env bash
# The demo: the full loop of a user's day on this machine. Installs what it needs, builds from
# scratch, builds a small brittle tension bar, starts a local dlsmd (the embedded local-mpirun
# backend), submits the model as a 2-rank job, watches its progress, fetches the per-rank result
# files while it runs and merges them for ParaView.
#   ./scripts/demo.sh            (root, or a user with sudo, on Debian 12)
# Output: demo-output/ (model, fetched results, results/merged/results.xdmf, merged/plots/*.png).
# The daemon's state (jobs, events, logs) is demo-output/state; the daemon is stopped at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/install-deps.sh build
build=${DLSM_BUILD_DIR:-build/demo}
rm -rf "$build"
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DDLSM_BUILD_TESTS=OFF
cmake --build "$build" -j "$(nproc)"
dlsm=$(realpath "$build/client/dlsm")
out=demo-output
rm -rf "$out"
mkdir -p "$out"
if [[ $(id -u) -eq 0 ]]; then export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1; fi
export DLSM_STATE_DIR=$(realpath "$out")/state
trap '"$dlsm" server stop >/dev/null 2>&1 || true' EXIT

echo "== 1. build a model: a brittle tension bar (dlsm model box)"
"$dlsm" model box --small --frames 10 -o "$out/bar"
"$dlsm" validate "$out/bar"
echo "== 2. start the local daemon"
"$dlsm" server start
echo "== 3. submit it as a 2-rank MPI job"
job=$("$dlsm" submit "$out/bar" --ranks 2 --threads 1)
echo "job: $job"
echo "== 4. fetch its result files while it runs (in the background), and watch it"
"$dlsm" fetch "$job" -o "$out/results" --follow >"$out/fetch.log" 2>&1 &
fetch_pid=$!
"$dlsm" watch "$job"
echo "== 5. wait for the fetch to finish and merge"
wait "$fetch_pid"
tail -n 3 "$out/fetch.log"
"$dlsm" status "$job"
echo
echo "Results:  $out/results (per-rank frames, history.csv, run.json)"
echo "ParaView: open $(pwd)/$out/results/merged/results.xdmf"
echo "Plots:    $out/results/merged/plots/"
