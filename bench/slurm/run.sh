#!/usr/bin/env bash
# Slurm backend benchmark (never part of the test run; issue 22, bench/README.md):
#   1. the daemon's CPU time per poll with N = 10, 100, 1000 queued jobs: N attempt folders with
#      a Slurm id each and a fake squeue printing N PENDING rows; per poll the tick() that takes
#      in squeue's answer + observe() of all N attempts (bench/slurm/poll_bench.cpp);
#   2. submit-to-sbatch latency: launch() → the Slurm id known (slurm.json written, observe()
#      returning the batch id), one submission at a time, with the real sbatch of a throw-away
#      Slurm cluster (tests/support/slurm_cluster.hpp: root, slurm-wlm, munge) and with a fake
#      sbatch that prints an id at once (bench/slurm/sbatch_latency.cpp).
# Prints the tables, then the ratios last (cost(1000)/cost(100) and cost(100)/cost(10): at most
# ~10, i.e. no faster than the job count; cost(1000) < 50 ms).
#   bench/slurm/run.sh [BUILD_DIR]     (default build; configured RelWithDebInfo if missing)
# Environment: DLSM_BENCH_POLLS (30 measured polls per N, at most 100), DLSM_BENCH_SUBMISSIONS
# (10), DLSM_BENCH_SLURM=0 skips the real cluster (e.g. not root).
set -euo pipefail
cd "$(dirname "$0")/../.."
build=${1:-${DLSM_BUILD_DIR:-build}}
polls=${DLSM_BENCH_POLLS:-30}
subs=${DLSM_BENCH_SUBMISSIONS:-10}
real=${DLSM_BENCH_SLURM:-1}
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$PWD}

if [[ ! -f $build/CMakeCache.txt ]]; then
  echo "== configuring $build (RelWithDebInfo)"
  gen=(); command -v ninja >/dev/null && gen=(-G Ninja)
  cmake -S . -B "$build" "${gen[@]}" -DCMAKE_BUILD_TYPE=RelWithDebInfo >/dev/null
fi
# The latency bench (both modes) links the tests' Slurm fixture: tests must be configured.
if grep -q '^DLSM_BUILD_TESTS:BOOL=OFF' "$build/CMakeCache.txt"; then
  echo "bench: $build has DLSM_BUILD_TESTS=OFF: the latency bench needs the tests' Slurm fixture" >&2
  exit 2
fi
targets=(dlsm-slurm-poll-bench dlsm-slurm-sbatch-latency)
echo "== building ${targets[*]} in $build ($(grep -m1 '^CMAKE_BUILD_TYPE' "$build/CMakeCache.txt" | cut -d= -f2))"
cmake --build "$build" --target "${targets[@]}" -j2 >/dev/null
bin=$build/bench/slurm

work=$(mktemp -d /tmp/dlsm-bench-slurm-XXXXXX)
trap 'rm -rf "$work"' EXIT
chmod 0755 "$work" # munged demands that every folder above its socket be searchable by all

echo "== poll cost: $polls polls per N after 3 warm-up polls (load average $(cut -d' ' -f1-3 /proc/loadavg))"
"$bin/dlsm-slurm-poll-bench" "$work/poll" "$polls" 10 100 1000 >"$work/poll.txt"
echo "== submit-to-sbatch latency: $subs submissions each"
"$bin/dlsm-slurm-sbatch-latency" fake "$work/fake" "$subs" >"$work/latency.txt"
if [[ $real != 0 ]]; then
  "$bin/dlsm-slurm-sbatch-latency" real "$work/real" "$subs" >>"$work/latency.txt"
fi

# key=value lines → the value of a key on the line of N=<n> / mode=<m>
val() { grep "^$1 " "$2" | tr ' ' '\n' | sed -n "s/^$3=//p"; }
ms() { awk -v u="$1" 'BEGIN { printf "%.3f", u / 1000 }'; }

echo
echo "CPU ms of the daemon per poll (RUSAGE_SELF user + system; median / max of $polls polls):"
echo
echo "| jobs N | squeue answer taken in (tick) | observe() of all N | per poll: both | per job (µs) | starting squeue (tick: fork + exec) | first observe of all N (reads their files, once) | the fake squeue's own CPU (RUSAGE_CHILDREN) |"
echo "|---|---|---|---|---|---|---|---|"
for n in 10 100 1000; do
  f=$work/poll.txt
  printf '| %s | %s / %s | %s / %s | **%s** / %s | %.2f | %s / %s | %s | %s / %s |\n' "$n" \
    "$(ms "$(val N=$n "$f" process_med)")" "$(ms "$(val N=$n "$f" process_max)")" \
    "$(ms "$(val N=$n "$f" observe_med)")" "$(ms "$(val N=$n "$f" observe_max)")" \
    "$(ms "$(val N=$n "$f" total_med)")" "$(ms "$(val N=$n "$f" total_max)")" \
    "$(awk -v t="$(val N=$n "$f" total_med)" -v n="$n" 'BEGIN { print t / n }')" \
    "$(ms "$(val N=$n "$f" spawn_med)")" "$(ms "$(val N=$n "$f" spawn_max)")" \
    "$(ms "$(val N=$n "$f" first_observe_us)")" \
    "$(ms "$(val N=$n "$f" child_med)")" "$(ms "$(val N=$n "$f" child_max)")"
done
echo
echo "Submit-to-sbatch latency, wall ms (median / max of $subs, one submission at a time):"
echo
echo "| sbatch | launch() call | launch() → Slurm id known |"
echo "|---|---|---|"
for m in fake real; do
  f=$work/latency.txt
  grep -q "^mode=$m " "$f" || continue
  name=$([[ $m == fake ]] && echo 'fake (`echo $$`: our own overhead)' || echo 'real (throw-away cluster)')
  printf '| %s | %s / %s | **%s** / %s |\n' "$name" \
    "$(ms "$(val mode=$m "$f" launch_med_us)")" "$(ms "$(val mode=$m "$f" launch_max_us)")" \
    "$(ms "$(val mode=$m "$f" known_med_us)")" "$(ms "$(val mode=$m "$f" known_max_us)")"
done

f=$work/poll.txt
t10=$(val N=10 "$f" total_med); t100=$(val N=100 "$f" total_med); t1000=$(val N=1000 "$f" total_med)
echo
echo "Ratios (medians of the per-poll CPU time):"
awk -v a="$t1000" -v b="$t100" -v c="$t10" 'BEGIN {
  printf "  cost(1000) / cost(100)                                 %6.2f   (target <= ~10: no faster than the job count)\n", a / b
  printf "  cost(100) / cost(10)                                   %6.2f   (target <= ~10)\n", b / c
  printf "  cost(1000), ms                                         %6.2f   (target < 50: %s)\n", a / 1000, (a < 50000 ? "met" : "MISSED")
}'
